# lumenseg-export: a trained model -> verified ONNX model folder (model.onnx + manifest.json).
#   lumenseg-export run=runs/demo/ensemble/final out=runs/demo/export/ensemble
#   lumenseg-export run=runs/demo kind=mf                      # -> runs/demo/mf/final, out runs/demo/export/mf
#   lumenseg-export checkpoints=[runs/demo/sf/final/checkpoint_final.pt,runs/demo/mf/final/checkpoint_final.pt] out=models/ens
#   lumenseg-export run=runs/demo/sf/final out=models/sf precisions=[int8,fp16]
defaults:
  - common
  - _self_

run: null                    # run folder or checkpoint file (or runs/<name> with kind=...)
checkpoints: null            # [SF, MF] checkpoints or run folders -> their ensemble (instead of run)
kind: null                   # sf | mf | ensemble: required with runs/<name>, checked otherwise
split: final                 # with runs/<name>: which <kind>/<split> run
checkpoint: final            # final | best | latest (in a run folder)
out: null                    # model folder; null: <run>/export (run folder), <run>/export/<kind> (runs/<name> + kind), else ${runs_dir}/${name}/export/<kind>
opset: null                  # null: the torch exporter's default
data:
  root: null                 # dataset for the parity check and INT8 calibration; null: the checkpoint's meta.dataset
parity:
  frames: 16                 # real dataset windows (the run's validation frames when splits.json is found)
  max_abs: 1.0e-4            # max |p_torch - p_onnx| over every pixel
  min_agreement: 0.999       # fraction of pixels whose thresholded masks agree
precisions: []               # reduced-precision variants to add: [int8] | [fp16] | [int8, fp16]
quantize:
  calibration_frames: 32     # INT8 static calibration windows (from the whole dataset)
  max_dsc_drop: 0.02         # a variant losing more median DSC (validation frames) gets no manifest
