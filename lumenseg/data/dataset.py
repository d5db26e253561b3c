"""SequenceDataset: one sample per frame t of every case, with the window [t-T+1, ..., t]."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from deploy.preprocess import bgr_to_rgb_resized, image_hw, resize_mask, to_chw_float
from deploy.sources import read_image
from lumenseg.data.case_fov import case_fov_mask
from lumenseg.data.format import CaseInfo, DatasetError, read_mask

MASK_RESIZE = ("nearest", "area")  # data.mask_resize: how a mask becomes the training target


def resize_mask_area(mask: np.ndarray, size: int | Sequence[int]) -> np.ndarray:
    """The lumen's coverage of each pixel of a (H, W) px target, 0..255 uint8 (INTER_AREA of the
    {0,1} mask): the boundary keeps its sub-pixel position, which nearest-neighbour sampling
    moves by up to a pixel (a nearest round trip 320x240 -> 128 -> 320x240 costs 0.03 DSC)."""
    h, w = image_hw(size)
    m = (np.asarray(mask) > 0).astype(np.float32)
    if m.shape[:2] != (h, w):
        m = cv2.resize(m, (w, h), interpolation=cv2.INTER_AREA)
    return np.rint(m * 255.0).astype(np.uint8)


def window_indices(frames: Sequence[int], pos: int, n_frames: int) -> list[int]:
    """Frame indices of the window ending at ``frames[pos]``, oldest first.

    The first frames of a case repeat frame 0 (``frames[0]``); a window never leaves its case.
    """
    return [frames[max(pos - k, 0)] for k in range(n_frames - 1, -1, -1)]


class SequenceDataset(Dataset):
    """Frames and masks of ``cases`` resized to ``image_size`` px, as windows of ``n_frames``.

    Sample: ``frames`` float32 [T, 3, H, W] in [0, 1] RGB (order [t-2, t-1, t] for T = 3),
    ``mask`` float32 [1, H, W] in {0, 1}, or in [0, 1] with ``mask_resize="area"`` (the lumen's
    coverage of each pixel: a soft target; scores threshold it at 0.5), ``case`` (str), ``frame`` (int).
    ``items`` restricts the targets to these (case, frame) pairs; windows still use the
    case's earlier frames. ``transform`` is a lumenseg.data.augment augmenter.
    Labels are cleared outside the case's field of view (case.json ``fov``, or a synthetic
    case's ``camera.border``; ``lumenseg.data.case_fov``) before resizing: the black border
    is never lumen, even in a mask edited after the import.
    """

    def __init__(
        self,
        cases: Sequence[CaseInfo],
        n_frames: int = 3,
        image_size: int | Sequence[int] = 128,
        transform=None,
        items: Sequence[tuple[str, int]] | None = None,
        cache: bool = True,
        mask_resize: str = "nearest",
    ) -> None:
        if n_frames not in (1, 3):
            raise ValueError(f"n_frames must be 1 or 3, got {n_frames}")
        if mask_resize not in MASK_RESIZE:
            raise ValueError(f"data.mask_resize: expected one of {list(MASK_RESIZE)}, got {mask_resize!r}")
        self.soft = mask_resize == "area"
        self.cases = {c.case_id: c for c in cases}
        self.n_frames = n_frames
        self.size = image_hw(image_size)
        self.transform = transform
        self.cache = cache
        self._frames: dict[tuple[str, int], np.ndarray] = {}
        self._masks: dict[tuple[str, int], np.ndarray] = {}
        self._fovs: dict[tuple[str, tuple[int, int]], np.ndarray | None] = {}
        pos = {(c.case_id, f): i for c in cases for i, f in enumerate(c.frames)}
        if items is None:
            items = [(c.case_id, f) for c in cases for f in c.frames]
        self.items: list[tuple[str, int, int]] = []
        for cid, f in items:
            if (cid, int(f)) not in pos:
                raise DatasetError(f"frame {f} of case {cid!r} is not in the dataset")
            self.items.append((cid, int(f), pos[(cid, int(f))]))
        if not self.items:
            raise DatasetError("SequenceDataset: no frames selected (empty case list or split)")

    def __len__(self) -> int:
        return len(self.items)

    def _rgb(self, cid: str, f: int) -> np.ndarray:
        key = (cid, f)
        if key in self._frames:
            return self._frames[key]
        img = bgr_to_rgb_resized(read_image(self.cases[cid].image_path(f), DatasetError), self.size)
        if self.cache:
            self._frames[key] = img
        return img

    def _mask(self, cid: str, f: int) -> np.ndarray:
        key = (cid, f)
        if key in self._masks:
            return self._masks[key]
        m = read_mask(self.cases[cid].mask_path(f))
        fov = self.fov(cid, m.shape)
        if fov is not None:
            m = m & fov
        m = resize_mask_area(m, self.size) if self.soft else resize_mask(m, self.size)
        if self.cache:
            self._masks[key] = m
        return m

    def fov(self, cid: str, shape: tuple[int, int]) -> np.ndarray | None:
        """The field of view of case ``cid`` at ``shape`` (uint8 {0,1}), None if none recorded."""
        key = (cid, tuple(shape))
        if key not in self._fovs:
            self._fovs[key] = case_fov_mask(self.cases[cid].meta, tuple(shape))
        return self._fovs[key]

    def window(self, i: int) -> tuple[list[np.ndarray], np.ndarray]:
        """The RGB uint8 frames (oldest first) and mask of item ``i`` before augmentation: {0,1},
        or with ``mask_resize="area"`` the lumen's coverage of each pixel in 0..255 (uint8)."""
        cid, f, p = self.items[i]
        idx = window_indices(self.cases[cid].frames, p, self.n_frames)
        return [self._rgb(cid, j) for j in idx], self._mask(cid, f)

    def __getitem__(self, i: int) -> dict:
        frames, mask = self.window(i)
        if self.transform is not None:
            seed = int(torch.randint(0, 2**31 - 1, (1,)).item())
            frames, mask = self.transform(frames, mask, seed, soft=self.soft)
        x = np.stack([to_chw_float(f) for f in frames])
        target = mask.astype(np.float32) / 255.0 if self.soft else mask.astype(np.float32)
        cid, f, _ = self.items[i]
        return {
            "frames": torch.from_numpy(x),
            "mask": torch.from_numpy(target[None]),
            "case": cid,
            "frame": f,
        }
