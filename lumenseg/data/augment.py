"""Augmentation with albumentations, one random draw shared by every frame of a window and its mask.

The paper's augmentations (90-degree rotations, flips, gamma, small zoom) plus colour jitter: the
held-out phantom has a hue the training cases never show, so hue shifts matter.
"""

from __future__ import annotations

from collections.abc import Mapping

import albumentations as A
import cv2
import numpy as np

from deploy.plumbing.config import check_keys
from servo.world.realism import apply_realism

DEFAULTS: dict = {
    "enabled": True,
    "rot90": True,
    "flip": True,
    "gamma": [80, 120],  # percent, albumentations' RandomGamma limits
    "zoom": 0.1,  # scale range 1 +/- zoom
    "hue": 0.08,  # fraction of the hue circle
    "brightness": 0.2,
    "contrast": 0.2,
    "saturation": 0.2,
    "p": 0.5,
    "realism": 0.0,  # probability that a window gets servo.world.realism effects (docs/world.md)
}


class WindowAugmenter:
    """Apply one albumentations pipeline with the same parameters to T frames and one mask."""

    def __init__(self, params: Mapping, n_frames: int = 3) -> None:
        self.n_frames = n_frames
        self.realism = float(params.get("realism", 0.0) or 0.0)
        self.extra = [f"image{i}" for i in range(1, n_frames)]
        self.params = dict(params)
        self._pipes: dict[tuple[bool, bool], A.Compose] = {}

    def _pipe(self, square: bool, soft: bool) -> A.Compose:
        """The pipeline for a square or not (a 90-degree rotation swaps H and W: non-square inputs
        get every transform but that one) binary or soft mask (resampled linearly)."""
        key = (square, soft)
        if key not in self._pipes:
            self._pipes[key] = self._compose(self.params, square and bool(self.params.get("rot90", True)), soft)
        return self._pipes[key]

    def _compose(self, params: Mapping, rot90: bool, soft: bool = False) -> A.Compose:
        p = float(params.get("p", DEFAULTS["p"]))
        ops: list = []
        if rot90:
            ops.append(A.RandomRotate90(p=p))
        if params.get("flip", True):
            ops += [A.HorizontalFlip(p=p), A.VerticalFlip(p=p)]
        zoom = float(params.get("zoom", 0.0) or 0.0)
        if zoom > 0:
            ops.append(A.Affine(scale=(1 - zoom, 1 + zoom), p=p, border_mode=0,
                                mask_interpolation=cv2.INTER_LINEAR if soft else cv2.INTER_NEAREST))
        gamma = params.get("gamma")
        if gamma:
            ops.append(A.RandomGamma(gamma_limit=tuple(gamma), p=p))
        jit = {k: float(params.get(k, 0.0) or 0.0) for k in ("brightness", "contrast", "saturation", "hue")}
        if any(jit.values()):
            ops.append(A.ColorJitter(**jit, p=p))
        return A.Compose(ops, additional_targets={k: "image" for k in self.extra}, seed=0)

    def __call__(
        self, frames: list[np.ndarray], mask: np.ndarray, seed: int, soft: bool = False
    ) -> tuple[list[np.ndarray], np.ndarray]:
        """frames: T RGB uint8 HxWx3 (oldest first); mask uint8 HxW {0,1}, or with ``soft`` the
        lumen's coverage 0..255 (``data.mask_resize=area``), returned the same way; seed: this
        draw's seed."""
        if len(frames) != self.n_frames:
            raise ValueError(f"augmenter built for {self.n_frames} frames, got {len(frames)}")
        h, w = frames[-1].shape[:2]
        pipe = self._pipe(h == w, soft)
        pipe.set_random_seed(int(seed))
        kw = {"image": frames[-1], "mask": mask}
        kw.update({k: f for k, f in zip(self.extra, frames[:-1], strict=True)})
        out = pipe(**kw)
        new = [out[k] for k in self.extra] + [out["image"]]
        cover = out["mask"] if soft else None
        mask = ((cover >= 128) if soft else (out["mask"] > 0)).astype(np.uint8)
        if self.realism > 0 and np.random.default_rng([int(seed), 7]).uniform() < self.realism:
            pairs = [apply_realism(f, mask, np.random.default_rng([int(seed), 8])) for f in new]
            new, after = [f for f, _ in pairs], pairs[-1][1]
            if soft:  # what an effect (a tool) hides is no longer lumen
                cover = np.where((mask > 0) & (after == 0), 0, cover).astype(np.uint8)
            mask = after
        return new, (cover if soft else mask)


def make_augmenter(cfg: Mapping | None, n_frames: int = 3) -> WindowAugmenter | None:
    """Build the augmenter from ``data.augment`` (None or enabled=false: no augmentation)."""
    if cfg is None:
        return None
    params = {**DEFAULTS, **check_keys(cfg, DEFAULTS, "data.augment")}
    if not params["enabled"]:
        return None
    return WindowAugmenter(params, n_frames)
