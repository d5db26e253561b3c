"""Figures of servo runs (matplotlib, Agg): tip path vs centreline, e_z along the path."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from deploy.plumbing.fileio import atomic_path


def plot_tip_path(tip_xyz, centerline_xyz, e_mm, path: str | Path, title: str = "") -> Path:
    """Top (x-z) and side (y-z) views of the tip path over the centreline, and e_z over z."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tip = np.asarray(tip_xyz, dtype=float).reshape(-1, 3)
    c = np.asarray(centerline_xyz, dtype=float).reshape(-1, 3)
    fig, ax = plt.subplots(3, 1, figsize=(6, 7), sharex=True)
    for a, k, lab in ((ax[0], 0, "x (mm)"), (ax[1], 1, "y (mm)")):
        a.plot(c[:, 2], c[:, k], "k--", lw=1, label="centreline")
        a.plot(tip[:, 2], tip[:, k], "C0", lw=1.2, label="tip")
        a.set_ylabel(lab)
    ax[0].legend(loc="best", fontsize=8)
    ax[2].plot(tip[:, 2], np.asarray(e_mm, dtype=float), "C3", lw=1)
    ax[2].set_ylabel("e_z (mm)")
    ax[2].set_xlabel("z along the stage axis (mm)")
    if title:
        ax[0].set_title(title)
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path, suffix=path.suffix) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return path
