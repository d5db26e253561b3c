# controller=anisotropic: the paper's controller with an anisotropic well, softer in x (the
# paper's proposed fix for its x overshoot; ours to implement). As experiments.variants=[...,
# anisotropic], laid over the run's controller.
defaults:
  - paper
  - _self_
gain_xy: [0.8, 1.0]
