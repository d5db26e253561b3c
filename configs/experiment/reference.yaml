# @package _global_
# The reference detector's recipe (ours, not the paper's), v3 (2026-12-14): SF and MF trained side by
# side (ablate.parallel), bf16 on this CPU; time measured in docs/training.md "The reference model". 128 px input, the
# paper's network (SF + MF, then the two-branch network fine-tuned jointly with L_DSC), trained
# on scripted camera paths plus the views the robot meets in closed loop (perturbed oracle
# navigation and centring trials, wall clips):
#   lumenseg-synth out=data/reference cases=22 frames=40 test_cases=2 seed=7
#   lumenseg-collect task=rounds experiment=reference
#   python -m lumenseg.model_card runs/reference/rounds --out models/reference
# lumenseg-train / lumenseg-ablate experiment=reference use the training part alone.
name: reference
threads: 1                   # one torch thread: two were no faster on the 2-core VM (docs/training.md)
data:
  image_size: 128
  workers: 0
  augment:
    hue: 0.15                # +/- 54 deg of hue (default 0.08): the appearance range between the training hues
  split:
    val_fraction: 0.2
train:
  max_epochs: 30             # v1 (2026-12-13): 12, v2 (2026-12-14): 24 with the plateau rule
  batch_size: 8
  lr: 1.0e-3
  early_stopping_patience: 30  # off: the cosine decides the lr; the best epoch's weights are kept
  progress: false
optim:
  schedule: cosine           # v3; v2's plateau rule (patience 4) dropped the lr once, at epoch 20, on a
  cosine:                    # val DSC that jumped 0.72-0.86 between epochs at lr 1e-3
    min_lr: 1.0e-5
model:
  joint:
    max_epochs: 3            # joint fine-tuning of the pre-trained members
    lr_scale: 0.1
cv:
  lr: [1.0e-3]
  batch_size: [8]
ablate:
  cv: false                  # one grid point: the values above
  average: true
# lumenseg-collect task=rounds experiment=reference:
rounds:
  n: 1                       # one training; rounds.n=2 adds a DAgger round (collect with the model, retrain: about 2x)
  base_data: data/reference
  experiment: reference
  oracle_trials: 8           # perturbed oracle trials whose views join round 0's data
collect:
  trials: 8
  eval_trials: 4             # unperturbed closed-loop trials with the trained model
  max_time_s: 40.0
  clip_frames: 8             # keep 8 consecutive frames every 50 (fewer near-duplicates)
  clip_every: 50
  centering_trials: 24       # + 24 centring trials (in front of the mould face, the lumen at the image edge)
  wall_clips: 40             # + 40 clips of 8 frames turning into the wall (about a quarter of them show no lumen)
