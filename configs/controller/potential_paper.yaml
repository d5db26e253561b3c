# controller=potential_paper: the paper's potential equations (U with psi1 = min(1, rho/delta),
# grad U = m dv/dt integrated), as a variant.
defaults:
  - paper
  - _self_
potential: paper
