# lumenseg-evaluate: score SF, MF and the ensemble on every frame of the held-out test cases.
#   lumenseg-evaluate name=demo data.root=data/synth
#   lumenseg-evaluate name=demo evaluate.models.mf=null          # leave a model out
#   lumenseg-evaluate data.root=DIR model_path=reference evaluate.cases=all   # an exported model on a test-only dataset
# Writes runs/<name>/evaluation/{summary.json, report.md, dsc_boxplot.png, overlays.png,
# predictions/<model>/<case>/<index>.png}. The test cases come from runs/<name>/splits.json.
# The evaluate.* keys are in configs/evaluation/default.yaml. _self_ first so that an
# experiment preset (last) can override anything.
defaults:
  - _self_
  - common
  - data: default
  - evaluation: default
  - experiment: null

threads: null                # torch intra-op CPU threads (null: torch default), as lumenseg-train's
model_path: null             # an exported model folder, .onnx or reference: evaluated alone (instead of evaluate.models), as in lumenseg-servo
