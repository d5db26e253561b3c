# lumenseg-demo (`make demo`): the whole pipeline on built-in simulated data, each step skipped when
# its output is already there:
#   synthesise data -> ablation (CV, retrain SF/MF, ensemble, Kruskal-Wallis report) -> ONNX export
#   with parity check -> navigation task on paths A-D with the exported ensemble -> report.md
#   lumenseg-demo                        # everything, into runs/demo/
#   lumenseg-demo servo.trials=3         # more navigation trials per path
defaults:
  - common
  - _self_

name: demo
data_root: data/synth
synth:
  cases: 12
  frames: 40
  seed: 0
  overrides: []              # extra overrides for lumenseg-synth (e.g. camera.width=160)
ablate_overrides: [experiment=demo]   # extra overrides for lumenseg-ablate
servo:
  trials: 1                  # navigation trials per path
  paths: [A, B, C, D]
  detectors: [oracle, onnx]  # the ground-truth mask vs the exported ensemble
  reference: true            # also run the shipped models/reference detector (when it is there)
  overrides: []              # extra overrides for lumenseg-servo
