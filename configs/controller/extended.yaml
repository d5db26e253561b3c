# Our extensions on top of the paper's controller (each can also be set alone on the paper's).
defaults:
  - paper
  - _self_
gain_xy: [0.8, 1.0]      # anisotropic well: softer in x (the paper's proposed fix for its x overshoot)
continuity_tau_s: 0.5    # no velocity jump when servoing (re)starts
jacobian_update:
  enabled: true
  method: broyden
  alpha: 0.3
  min_dq_rev: 0.01
