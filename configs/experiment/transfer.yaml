# @package _global_
# Real-frame transfer fine-tune (issue 26 part 3; ours, not the paper's): the reference recipe,
# started from models/reference, on the reference's own data (its scripted renders and the
# oracle's closed-loop views, so the simulated skills stay) plus renders with the
# video-endoscope look, wall cases (no lumen in view) and FDA alignment to unlabelled
# TUNING-split real frames (docs/results/real-frames.md, "Transfer v2"):
#   lumenseg-synth out=data/reference cases=22 frames=40 test_cases=2 seed=7
#   lumenseg-collect experiment=reference detector=oracle out=data/loop_oracle \
#       collect.prefix=oracle collect.trials=8
#   lumenseg-synth out=data/look prefix=look cases=40 frames=24 test_cases=0 seed=28 \
#       endoscope.share=1.0 wall_cases.share=0.3 align.method=fda align.share=0.6 \
#       "align.frames=data/real_tuning/*"          # the tuning split's images only
#   python -m lumenseg.collection.rounds merge data/transfer2 data/reference data/loop_oracle data/look
#   lumenseg-train model=sf experiment=transfer data.root=data/transfer2
#   lumenseg-train model=mf experiment=transfer data.root=data/transfer2
#   lumenseg-train model=ensemble experiment=transfer data.root=data/transfer2 train.init_from=null
#   lumenseg-export run=runs/transfer/ensemble/final out=runs/transfer/export/ensemble
# v4 ("Transfer v4" on that page) drew the look with trajectory.tilt_deg=45 wall_cases.share=0.15
# beside a quarter of plain frames, 10 epochs: 43 % on the tuning split, 20 % held-out (v2 18 %).
# max_epochs is the recipe's; the 2-core machine allowed fewer (the results page says how many).
defaults:
  - reference
  - _self_
name: transfer
train:
  init_from: reference
  max_epochs: 8
  lr: 3.0e-4
  early_stopping_patience: 8
