# @package _global_
# The reference detector's recipe (ours, not the paper's), v10 (2026-12-21): v9's recipe (160 px
# input, coverage targets, at most 36 epochs) with early stopping after 12 epochs, so that MF
# trains on at the lower lr (v9's MF stopped 3 epochs after its lr drop). v9 is v8-36's recipe
# from scratch (docs/results/detector.md, -v10.md). v6 (2026-12-14): v2's recipe with
# loss.name=bce_dice (v2: the paper's L_DSC), early stopping after 8 epochs (v4: 6) and the
# real-frame effects on 30 % of the training windows (v5: none); SF and MF train side by side
# (ablate.parallel=auto). docs/results/detector.md has v4, v5 and v6.
# v2 took about 64 min on 2 CPU cores with SF and MF one after another; v4's training 27.5 min
# side by side (docs/training.md "The reference model"). v3 (30 epochs, optim.schedule=cosine)
# scored lower on the held-out set and was not shipped (docs/results/detector.md).
# The paper's network (SF + MF, then the two-branch network fine-tuned jointly),
# trained on scripted camera paths plus the views the robot meets in closed loop (perturbed
# oracle navigation and centring trials, wall clips):
#   lumenseg-synth out=data/reference cases=22 frames=40 test_cases=2 seed=7
#   lumenseg-collect task=rounds experiment=reference
#   python -m lumenseg.export.model_card runs/reference/rounds --out models/reference
# lumenseg-train / lumenseg-ablate experiment=reference use the training part alone.
name: reference
threads: 1                   # one torch thread: two were no faster on the 2-core VM (docs/training.md)
data:
  image_size: 160            # v9/v10: 160 px (v6: 128)
  mask_resize: area          # v9/v10: soft targets, the lumen's coverage of each input pixel (v6: nearest)
  workers: 0
  augment:
    hue: 0.15                # +/- 54 deg of hue (default 0.08): the appearance range between the training hues
    realism: 0.3             # v6: haze, specular, fluid, ... (servo/world/realism.py) on 30 % of the windows
  split:
    val_fraction: 0.2
train:
  max_epochs: 36             # v9/v10: 36 (v1: 12, v2-v6: 24)
  batch_size: 8
  lr: 1.0e-3
  early_stopping_patience: 12 # v10: 12 (v5-v9: 8; v4: 6, which stopped v4's MF one epoch after its lr drop (epoch 18 of
                             # 24, val DSC best at 12). 8 leaves 3 epochs at the lower lr, not 4:
                             # ReduceLROnPlateau drops the lr after patience + 1 = 5 epochs without a
                             # better val DSC (2026-12-21, docs/results/detector.md));
                             # 12 leaves 7 epochs at the lower lr
  progress: false
loss:
  name: bce_dice             # v4: BCE + Dice (ours); the paper trains with L_DSC (loss.name=dice, v2)
optim:
  plateau:
    patience: 4                # v1: 2 (the lr dropped at epoch 7 on a noisy val DSC)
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
