# @package _global_
# Real-frame transfer fine-tune (issue 26 part 3; ours, not the paper's): the reference recipe,
# started from models/reference, on renders with the video-endoscope look and FDA alignment to
# unlabelled TUNING-split real frames (docs/results/real-frames.md):
#   lumenseg-synth out=data/endoB cases=30 frames=24 test_cases=2 seed=26 endoscope.share=0.75 \
#       align.method=fda align.share=0.6 "align.frames=data/real_tuning/*.jpg"
#   lumenseg-train model=sf experiment=transfer data.root=data/endoB
#   lumenseg-train model=mf experiment=transfer data.root=data/endoB
#   lumenseg-export run=runs/transfer/sf/final out=runs/transfer/export/sf
# The measured candidate had 2 SF epochs (the shared machine allowed no more); max_epochs is what
# the recipe asks for on a quiet machine.
defaults:
  - reference
  - _self_
name: transfer
train:
  init_from: reference
  max_epochs: 8
  lr: 3.0e-4
  early_stopping_patience: 8
