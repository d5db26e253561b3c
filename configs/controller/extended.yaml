# controller=extended: our extensions together on top of the paper's controller (each is also a
# variant of its own: online, continuity, anisotropic). As experiments.variants=[..., extended],
# the keys below (not the defaults) are laid over the run's controller.
defaults:
  - paper
  - _self_
gain_xy: [0.8, 1.0]      # anisotropic well: softer in x (the paper's proposed fix for its x overshoot)
continuity_tau_s: 0.5    # no velocity jump when servoing (re)starts
jacobian_update:
  enabled: true          # online J_hat update (method, alpha, min_dq_rev: paper.yaml's)
