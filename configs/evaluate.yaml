# lumenseg-evaluate: score SF, MF and the ensemble on every frame of the held-out test cases.
#   lumenseg-evaluate name=demo data.root=data/synth
#   lumenseg-evaluate name=demo evaluate.models.mf=null          # leave a model out
# Writes runs/<name>/evaluation/{summary.json, report.md, dsc_boxplot.png, overlays.png,
# predictions/<model>/<case>/<index>.png}. The test cases come from runs/<name>/splits.json.
defaults:
  - _self_
  - common
  - data: default
  - experiment: null            # a preset (e.g. experiment=paper) overrides data.* and evaluate.*

evaluate:
  models:                       # model key -> run folder (its checkpoint_<checkpoint>.pt) or a .pt file
    sf: ${runs_dir}/${name}/sf/final
    mf: ${runs_dir}/${name}/mf/final
    ensemble: ${runs_dir}/${name}/ensemble/final
  checkpoint: final             # final | best | latest (of each run folder)
  batch_size: 8
  device: auto                  # auto | cpu | cuda | cuda:N
  n_overlays: 6                 # test frames shown in overlays.png (evenly spaced)
  save_predictions: true        # predictions/<model>/<case>/<index>.png (0/255 masks, frame size)
  out_dir: ${runs_dir}/${name}/evaluation
