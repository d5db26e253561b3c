"""The README montage of synthetic frames: frames (top) and their lumen masks as a green contour
with the ground-truth centre (bottom), for several phantoms and hues; the last column shows the
held-out test hue.

    lumenseg-synth montage_only=true                 # writes docs/img/samples.png
    python -m lumenseg.data.synth_montage [PATH]
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from pathlib import Path

import cv2
import numpy as np
from omegaconf import DictConfig

from deploy.plumbing.config import CONFIG_DIR, plain_config
from deploy.plumbing.fileio import atomic_path
from lumenseg.data.synth import case_plan, render_case
from servo.world.trajectory import TrajectoryParams

N_COLUMNS = 6
TILE_W = 240


def _overlay(img_bgr: np.ndarray, mask: np.ndarray, center) -> np.ndarray:
    out = img_bgr.copy()
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(out, contours, -1, (0, 255, 0), 2)
    if center is not None:
        cv2.drawMarker(out, (int(round(center[0])), int(round(center[1]))), (0, 255, 255),
                       cv2.MARKER_CROSS, 14, 2)
    return out


def montage_image(cfg: DictConfig | Mapping, columns: int = N_COLUMNS) -> np.ndarray:
    """BGR montage: one column per case (frames spread through the case)."""
    c = plain_config(cfg)
    cam, phc = dict(c.get("camera") or {}), dict(c.get("phantom") or {})
    tcfg = dict(c.get("trajectory") or {})
    tcfg.pop("mode", None)
    traj = TrajectoryParams.from_dict(tcfg)
    plan = case_plan(max(columns, 2), 1, int(c["seed"]), phc)
    plan = plan[: columns - 1] + plan[-1:]           # the last column: the held-out hue
    cols = []
    for j, e in enumerate(plan):
        res = list(render_case(e, 20, cam, phc, traj))
        if j % 2 == 0:  # every other column: the view with the lumen farthest off-centre
            w, h = res[0].mask.shape[1], res[0].mask.shape[0]
            off = [np.hypot(x.center_px[0] - w / 2, x.center_px[1] - h / 2)
                   if x.center_px else -1.0 for x in res]
            r = res[int(np.argmax(off))]
        else:
            r = res[len(res) // 2]
        img = np.ascontiguousarray(r.image_rgb[..., ::-1])
        tile = np.concatenate([img, _overlay(img, r.mask, r.center_px)], 0)
        h = int(round(tile.shape[0] * TILE_W / tile.shape[1]))
        tile = cv2.resize(tile, (TILE_W, h), interpolation=cv2.INTER_AREA)
        label = f"{e['path']} hue {e['hue']:.0f}" + (" (test)" if e["held_out_hue"] else "")
        cv2.putText(tile, label, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1,
                    cv2.LINE_AA)
        cols.append(tile)
    return np.concatenate(cols, 1)


def write_montage(cfg: DictConfig | Mapping, path: str | Path | None = None) -> Path:
    """Render the montage and write it (atomically) to ``path`` or cfg.montage_path."""
    c = plain_config(cfg)
    path = Path(path or c["montage_path"])
    with atomic_path(path, suffix=".png") as tmp:
        if not cv2.imwrite(str(tmp), montage_image(c)):
            raise OSError(f"{path}: could not write PNG")
    return path


def main(argv: list[str] | None = None) -> None:
    from hydra import compose, initialize_config_dir

    argv = sys.argv[1:] if argv is None else argv
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("synth")
    print(write_montage(cfg, argv[0] if argv else None))


if __name__ == "__main__":
    main()
