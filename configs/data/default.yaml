# Dataset, input size, loading, augmentation and the case-grouped splits.
root: data/synth
image_size: 128              # px, int or [H, W]; a multiple of the model stride (16)
n_frames: 3                  # every model kind gets the window [t-2, t-1, t] (SF uses the last)
workers: 2                   # DataLoader worker processes (0: load in the main process)
cache: true                  # keep decoded, resized frames in memory
mask_resize: nearest         # the training target at image_size: nearest ({0,1}) | area (the lumen's
                             #   coverage of each pixel, a soft target; ours, docs/training.md)
augment:                     # lumenseg.data.augment (one draw shared by the window and its mask)
  enabled: true
  rot90: true
  flip: true
  gamma: [80, 120]           # percent
  zoom: 0.1                  # scale 1 +/- zoom
  hue: 0.08                  # fraction of the hue circle
  brightness: 0.2
  contrast: 0.2
  saturation: 0.2
  p: 0.5                     # probability of each transform
  realism: 0.0               # probability that a window gets the real-frame effects (docs/world.md)
split:                       # written once to runs/<name>/splits.json (lumenseg.data.splits)
  test_cases: null           # null: dataset.json's test_cases, else test_fraction of the cases
  test_fraction: 0.2
  n_folds: 3
  val_fraction: 0.3          # final split: fraction of the non-test frames used for validation
  grouped_final: false       # true: the final val set holds whole cases
  seed: 0                    # fixed on purpose: the splits do not change with the training seed
