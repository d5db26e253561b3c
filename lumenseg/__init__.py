"""lumenseg: lumen segmentation networks (SF, MF, ensemble), training, evaluation and export."""

__version__ = "0.1.0"
