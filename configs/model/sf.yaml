# Single-frame residual U-Net on I(t).
kind: sf
filters: [16, 32, 48, 64]    # channels per encoder level; the bridge repeats the last; stride 2**len
mf_stem: conv3d              # unused by SF (kept so every model config has the same keys)
