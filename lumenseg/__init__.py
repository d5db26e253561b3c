"""lumenseg: lumen segmentation networks (SF, MF, ensemble), training, evaluation and export."""

import os as _os

# OpenMP workers that busy-wait make torch on a small shared CPU collapse (measured on a 2-core
# machine: 2 threads gave 2 images/s instead of 60 as soon as another process needed a core).
# Set before torch is imported; an explicit OMP_WAIT_POLICY in the environment wins.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"
