# @package evaluate
# Test-set evaluation settings, shared by lumenseg-evaluate and lumenseg-ablate (cfg.evaluate.*).
models:                       # model key -> run folder (its checkpoint_<checkpoint>.pt), a .pt file, or an exported model folder / .onnx / reference (scored through deploy.LumenDetector)
  sf: ${runs_dir}/${name}/sf/final
  mf: ${runs_dir}/${name}/mf/final
  ensemble: ${runs_dir}/${name}/ensemble/final
cases: test                   # test: the held-out test cases of runs/<name>/splits.json | all: every frame of data.root (a test-only dataset, no splits)
baselines: [darkest]          # classical detectors scored beside the networks (deploy/darkest.py); [] = none
checkpoint: final             # final | best | latest (of each run folder)
batch_size: 8
device: auto                  # auto | cpu | cuda | cuda:N
amp: auto                     # auto: bf16 autocast + channels_last on CUDA and on CPUs with AVX512-BF16/AMX (the train.amp rule) | true | false
n_overlays: 6                 # test frames shown in overlays.png (evenly spaced; 0: no overlays.png)
save_predictions: true        # predictions/<model>/<case>/<index>.png (0/255 masks, frame size)
out_dir: ${runs_dir}/${name}/evaluation
