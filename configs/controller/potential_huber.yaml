# controller=potential_huber: the huber well (ours; paper.yaml's default), as a variant that
# sets it whatever controller.potential says.
defaults:
  - paper
  - _self_
potential: huber
