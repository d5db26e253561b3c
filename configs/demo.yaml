# lumenseg-demo (`make demo`): the whole pipeline on built-in simulated data, each step skipped when
# its output is already there (<= 5 min on 2 cores, issue 29):
#   synthesise data -> ablation (train SF/MF, the jointly trained ensemble, Kruskal-Wallis report;
#   no CV: the demo's grid is one point, it would choose nothing) -> ONNX export with parity
#   check -> navigation task on paths A-D with the exported ensemble (160x120 camera) -> report.md
#   lumenseg-demo 'ablate_overrides=[experiment=demo]'   # with the 3-fold CV (about 3 min more)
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
ablate_overrides: [experiment=demo, ablate.cv=false]   # extra overrides for lumenseg-ablate
servo:
  trials: 1                  # navigation trials per path
  paths: [A, B, C, D]
  detectors: [oracle, onnx]  # the ground-truth mask vs the exported ensemble
  reference: true            # also run the shipped models/reference detector (when it is there)
  overrides: [rig.camera.width=160, rig.camera.height=120]   # extra overrides for lumenseg-servo
                             # (the sim camera at half size: rendering is most of a trial's time)
