"""The one input contract between a camera frame and the network, in plain numpy + OpenCV.

Training (lumenseg.data), evaluation, export parity checks and the deploy runtime all call these
functions, so the rig feeds the network exactly what it was trained on:

1. the camera frame is BGR uint8 (OpenCV's order), any size;
2. it is resized to the network input (H, W) px with INTER_AREA when shrinking and INTER_LINEAR
   when enlarging, and converted to RGB;
3. it is scaled to float32 in [0, 1] (x / 255) and laid out channels-first.

No mean/std is applied (BatchNorm after the first convolution absorbs it); ``NORMALIZATION``
records that so the manifest of an exported model can say exactly what to do.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence

import cv2
import numpy as np

NORMALIZATION: dict = {
    "color_order": "RGB",
    "input_dtype": "float32",
    "scale": 1.0 / 255.0,
    "mean": [0.0, 0.0, 0.0],
    "std": [1.0, 1.0, 1.0],
    "resize": "area-when-shrinking,linear-when-enlarging",
    "layout": "NTCHW",
}


def image_hw(size: object, what: str = "image size",
             convert: Callable[[object], int] = int) -> tuple[int, int]:
    """An image size, one number (square) or [H, W], as (H, W) px: the one reading of
    ``data.image_size`` and of a checkpoint's ``image_size`` (height first, as numpy's shape).

    Each value goes through ``convert`` (``int``; the training checks pass a stricter one).
    Anything but one value or two: ValueError("<what>=<size>: expected an int or [H, W]").
    """
    if isinstance(size, str | bytes) or not isinstance(size, Iterable):
        return convert(size), convert(size)
    vals = list(size)
    if len(vals) != 2:
        raise ValueError(f"{what}={size!r}: expected an int or [H, W]")
    return convert(vals[0]), convert(vals[1])


def _interp(src_hw: tuple[int, int], dst_hw: tuple[int, int]) -> int:
    shrinking = dst_hw[0] * dst_hw[1] < src_hw[0] * src_hw[1]
    return cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR


def check_frame(frame: np.ndarray, what: str = "frame") -> None:
    """Raise ValueError unless ``frame`` is a uint8 HxWx3 array."""
    if not isinstance(frame, np.ndarray):
        raise ValueError(f"{what}: expected a numpy array, got {type(frame).__name__}")
    if frame.dtype != np.uint8:
        raise ValueError(f"{what}: expected dtype uint8, got {frame.dtype}")
    if frame.ndim != 3 or frame.shape[2] != 3:
        raise ValueError(f"{what}: expected shape HxWx3 (BGR), got {frame.shape}")
    if frame.shape[0] == 0 or frame.shape[1] == 0:
        raise ValueError(f"{what}: empty {frame.shape[1]}x{frame.shape[0]} (WxH) image")


def bgr_to_rgb_resized(frame_bgr: np.ndarray, size: int | Sequence[int]) -> np.ndarray:
    """Resize a BGR uint8 frame to ``size`` = (H, W) px and return it as RGB uint8."""
    check_frame(frame_bgr)
    h, w = image_hw(size)
    src = frame_bgr.shape[:2]
    if src != (h, w):
        frame_bgr = cv2.resize(frame_bgr, (w, h), interpolation=_interp(src, (h, w)))
    return cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2RGB)


def to_chw_float(rgb: np.ndarray) -> np.ndarray:
    """RGB uint8 HxWx3 -> float32 3xHxW in [0, 1]."""
    return np.ascontiguousarray(rgb.transpose(2, 0, 1), dtype=np.float32) * np.float32(
        NORMALIZATION["scale"]
    )


def preprocess_frame(frame_bgr: np.ndarray, size: int | Sequence[int]) -> np.ndarray:
    """One camera frame (BGR uint8) -> network frame float32 [3, H, W]."""
    return to_chw_float(bgr_to_rgb_resized(frame_bgr, size))


def preprocess_frame_into(frame_bgr: np.ndarray, size: int | Sequence[int], out: np.ndarray,
                          scratch: np.ndarray | None = None) -> np.ndarray:
    """``preprocess_frame`` written into ``out`` (float32 [3, H, W]), bit for bit the same
    values, without the intermediate RGB and float copies; ``scratch`` (uint8 [H, W, 3]) takes
    the resized frame. The caller checks the frame (``check_frame``)."""
    h, w = image_hw(size)
    src = frame_bgr.shape[:2]
    if src != (h, w):
        if scratch is None or scratch.shape != (h, w, 3):
            scratch = np.empty((h, w, 3), np.uint8)
        frame_bgr = cv2.resize(frame_bgr, (w, h), dst=scratch, interpolation=_interp(src, (h, w)))
    scale = np.float32(NORMALIZATION["scale"])
    for c in range(3):  # RGB plane c is BGR channel 2 - c; uint8 -> float32 then x scale
        np.multiply(frame_bgr[:, :, 2 - c], scale, out=out[c], dtype=np.float32)
    return out


def preprocess_window(frames_bgr: Sequence[np.ndarray], size: int | Sequence[int]) -> np.ndarray:
    """Frames [t-T+1 .. t] (BGR uint8, oldest first) -> float32 [1, T, 3, H, W]."""
    return np.stack([preprocess_frame(f, size) for f in frames_bgr])[None]


def probability_mask(prob: np.ndarray, size: int | Sequence[int], threshold: float = 0.5) -> np.ndarray:
    """The {0,1} uint8 mask at (H, W) px of a network-size probability map: resized first
    (INTER_LINEAR), then thresholded, so the boundary falls between network pixels. The
    detector's camera-size mask and the evaluation's full-size prediction both use this rule."""
    h, w = image_hw(size)
    p = np.asarray(prob, dtype=np.float32)
    if p.shape[:2] != (h, w):
        p = cv2.resize(p, (w, h), interpolation=cv2.INTER_LINEAR)
    return (p >= threshold).astype(np.uint8)


def resize_mask(mask: np.ndarray, size: int | Sequence[int]) -> np.ndarray:
    """Resize a binary mask (any non-zero = lumen) to (H, W) px with nearest neighbour -> {0,1} uint8."""
    h, w = image_hw(size)
    m = (np.asarray(mask) > 0).astype(np.uint8)
    if m.shape[:2] != (h, w):
        m = cv2.resize(m, (w, h), interpolation=cv2.INTER_NEAREST)
    return m
