"""The ring buffer of the last T network frames, laid out as the model input [1, T, 3, H, W]."""

from __future__ import annotations

import numpy as np


class FrameWindow:
    """Last ``T`` preprocessed frames, oldest first ([t-T+1, ..., t], the training order).

    The first frame pushed after construction or ``reset()`` fills every slot (as training pads
    the start of a case by repeating frame 0).
    """

    def __init__(self, T: int, shape_chw: tuple[int, int, int]) -> None:
        if T < 1:
            raise ValueError(f"FrameWindow: T = {T}, expected >= 1")
        self.T = T
        self.shape_chw = tuple(shape_chw)
        self._buf = np.zeros((1, T, *self.shape_chw), dtype=np.float32)
        self._empty = True

    def reset(self) -> None:
        self._empty = True

    @property
    def empty(self) -> bool:
        return self._empty

    def push(self, frame_chw: np.ndarray) -> np.ndarray:
        """Append one float32 [3, H, W] frame; return the window [1, T, 3, H, W] (a view: copy it
        if you keep it past the next push)."""
        if frame_chw.shape != self.shape_chw:
            raise ValueError(f"FrameWindow.push: frame shape {frame_chw.shape}, expected "
                             f"{self.shape_chw}")
        if self._empty:
            self._buf[0, :] = frame_chw
            self._empty = False
        else:
            if self.T > 1:
                self._buf[0, :-1] = self._buf[0, 1:].copy()
            self._buf[0, -1] = frame_chw
        return self._buf
