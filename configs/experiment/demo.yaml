# @package _global_
# The demo preset: the whole protocol on the synthetic dataset in minutes on 2 CPU cores.
# Same architecture as the paper (filters 16-64); smaller input (64 px), a one-point grid and few
# epochs. `lumenseg-ablate experiment=demo`, or simply `make demo`.
name: demo
threads: 1                 # torch CPU threads: 2 threads on a 2-core VM were 30x slower under any other load
data:
  image_size: 64
  workers: 0
train:
  max_epochs: 6
  batch_size: 8
  lr: 1.0e-3
cv:
  lr: [1.0e-3]
  batch_size: [8]
model:
  joint:
    max_epochs: 2          # the ensemble's joint fine-tuning after SF and MF (keeps the demo short)
