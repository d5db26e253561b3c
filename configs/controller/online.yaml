# controller=online: the paper's controller with the online J_hat update (ours, beyond the paper).
# As experiments.variants=[..., online], the keys below are laid over the run's controller.
defaults:
  - paper
  - _self_
jacobian_update:
  enabled: true
