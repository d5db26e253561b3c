"""Case-organised datasets: on-disk format, checks, importers, windows, augmentation, splits."""
