# Adam + a learning-rate schedule (the initial learning rate itself is train.lr).
name: adam
betas: [0.9, 0.999]
eps: 1.0e-8
weight_decay: 0.0
plateau:
  factor: 0.1                # lr x0.1 ...
  patience: 10               # ... after 10 epochs without a better val DSC
  min_lr: 0.0
schedule: plateau            # plateau: ReduceLROnPlateau on the val DSC | cosine: cosine decay over the epochs
cosine:
  min_lr: 1.0e-5             # the lr of the last epoch
  warmup_epochs: 0           # linear warm-up from train.lr / 10 over the first N epochs
