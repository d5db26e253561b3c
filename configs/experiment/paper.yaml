# @package _global_
# The paper's settings (Lazo et al. 2022): 256 px input, Adam 1e-3, batch 8, early stopping 15,
# lr x0.1 on plateau (10), Dice loss; the CV grid is lr {1e-3, 1e-4, 1e-5} x batch {4, 8, 16}.
#   lumenseg-train experiment=paper model=mf
name: paper
data:
  image_size: 256
train:
  max_epochs: 300
  batch_size: 8
  lr: 1.0e-3
  early_stopping_patience: 15
loss:
  name: dice
optim:
  plateau:
    factor: 0.1
    patience: 10
