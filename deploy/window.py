"""The ring buffer of the last T network frames, laid out as the model input [1, T, 3, H, W]."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


class FrameWindow:
    """Last ``T`` preprocessed frames, oldest first ([t-T+1, ..., t], the training order).

    The first frame pushed after construction or ``reset()`` fills every slot (as training pads
    the start of a case by repeating frame 0).

    Stored as 2T slots, each frame written to slot i and i + T, so that the window is always the
    contiguous slice [i + 1, i + T]: a push writes the new frame twice and moves nothing else.
    """

    def __init__(self, T: int, shape_chw: tuple[int, int, int]) -> None:
        if T < 1:
            raise ValueError(f"FrameWindow: T = {T}, expected >= 1")
        self.T = T
        self.shape_chw = tuple(shape_chw)
        self._buf = np.zeros((2 * T, *self.shape_chw), dtype=np.float32)
        self._i = T - 1  # slot of the newest frame (0 .. T-1)
        self._empty = True

    def reset(self) -> None:
        self._empty = True

    @property
    def empty(self) -> bool:
        return self._empty

    def push_with(self, write: Callable[[np.ndarray], object]) -> np.ndarray:
        """Append one frame that ``write(out)`` writes into ``out`` (a float32 [3, H, W] view of
        the buffer, e.g. deploy.preprocess.preprocess_frame_into); return the window
        [1, T, 3, H, W] (a view: copy it if you keep it past the next push)."""
        T = self.T
        if self._empty:
            self._i = T - 1
            write(self._buf[T - 1])
            self._buf[:] = self._buf[T - 1]
            self._empty = False
        else:
            self._i = (self._i + 1) % T
            write(self._buf[self._i])
            self._buf[self._i + T] = self._buf[self._i]
        return self._buf[None, self._i + 1:self._i + 1 + T]

    def push(self, frame_chw: np.ndarray) -> np.ndarray:
        """Append one float32 [3, H, W] frame; return the window [1, T, 3, H, W] (a view: copy it
        if you keep it past the next push)."""
        if frame_chw.shape != self.shape_chw:
            raise ValueError(f"FrameWindow.push: frame shape {frame_chw.shape}, expected "
                             f"{self.shape_chw}")
        return self.push_with(lambda out: np.copyto(out, frame_chw))
