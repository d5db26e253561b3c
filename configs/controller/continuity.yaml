# controller=continuity: the paper's controller with the continuity term (ours): no velocity jump
# when servoing (re)starts. As experiments.variants=[..., continuity], laid over the run's controller.
defaults:
  - paper
  - _self_
continuity_tau_s: 0.5
