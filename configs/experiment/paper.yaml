# @package _global_
# The paper's settings (Lazo et al. 2022): 256 px input, Adam, Dice loss, early stopping 15, lr x0.1
# on plateau (10). The paper picks lr and batch size by 3-fold CV over lr {1e-3, 1e-4, 1e-5} x
# batch {4, 8, 16} (lumenseg-cv); 1e-3 / 8 below are only the starting point.
#   lumenseg-train experiment=paper model=mf
name: paper
data:
  image_size: 256
train:
  max_epochs: 300            # not in the paper (early stopping ends the run); our cap
  batch_size: 8
  lr: 1.0e-3
  early_stopping_patience: 15
loss:
  name: dice
optim:
  plateau:
    factor: 0.1
    patience: 10
