# Multi-frame model: temporal stem over [I(t-2), I(t-1), I(t)] + residual U-Net.
kind: mf
filters: [16, 32, 48, 64]
mf_stem: conv3d              # conv3d: Conv3d(3->16, 3x3x3, no temporal padding)+BN+ReLU | stack: 9-channel input
