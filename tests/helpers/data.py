"""A tiny synthetic dataset (a dark disc = lumen on a textured wall) for tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lumenseg.data.format import write_case, write_dataset_json
from lumenseg.data.toy import toy_frames


def make_toy_dataset(
    root: str | Path,
    n_cases: int = 5,
    n_frames: int = 6,
    size: tuple[int, int] = (32, 32),
    seed: int = 0,
    test_cases: list[str] | None = None,
) -> Path:
    """Write ``n_cases`` cases of ``n_frames`` frames of ``size`` = (H, W) px to ``root``."""
    root = Path(root)
    rng = np.random.default_rng(seed)
    ids = []
    for k in range(n_cases):
        cid = f"case{k:02d}"
        frames, masks = toy_frames(n_frames, size, rng)
        write_case(root, cid, frames, masks,
                   {"source": "synthetic", "subject": f"toy{k}", "hue": None, "fps": 10, "seed": seed})
        ids.append(cid)
    extra = {"source": "toy"}
    if test_cases is not None:
        extra["test_cases"] = list(test_cases)
    write_dataset_json(root, "toy", ids, **extra)
    return root
