"""The operator of a hardware session (console prompts) and its automated stand-in on the HIL bench."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator

import numpy as np


class OperatorAbort(RuntimeError):
    """The operator answered 'q' at a prompt: stop the session (motors already stopped)."""

    exit_code = 1  # deploy/plumbing/commands.py


def _log(msg: str) -> None:
    print(f"[operator] {msg}", file=sys.stderr, flush=True)


class ConsoleOperator:
    """Prompts on the terminal; Enter goes on, 'q' aborts. ``auto`` answers every prompt itself."""

    automated = False

    def __init__(self, input_fn: Callable[[str], str] = input, log: Callable[[str], None] = _log,
                 auto: bool = False):
        self.input_fn, self.log, self.auto = input_fn, log, bool(auto)

    def confirm(self, msg: str) -> None:
        if self.auto:
            self.log(f"{msg} [auto]")
            return
        try:
            ans = self.input_fn(f"{msg}\n  [Enter] go on, [q] quit: ")
        except EOFError as e:
            raise OperatorAbort("no operator input (stdin closed)") from e
        if ans.strip().lower() in ("q", "quit", "n", "no"):
            raise OperatorAbort(f"operator quit at: {msg}")

    def touch(self, label: str, point_model_mm: np.ndarray) -> None:
        """Ask for the tracked pointer on a mould corner; returns when the operator confirms."""
        p = ", ".join(f"{x:.1f}" for x in np.asarray(point_model_mm, float))
        self.confirm(f"Touch {label} (mould frame [{p}] mm) with the tracked pointer and hold it still")

    def release(self) -> None:
        pass


class HilOperator:
    """Automated operator of the HIL bench: places the simulated pointer, confirms every prompt.

    The simulated mould is where the path model says (mould frame = world frame), so a corner is
    touched at its model coordinates plus N(0, touch_noise_mm^2) per axis, and the lumen is traced
    by ``trace_points`` placements along the centreline with N(0, trace_scatter_mm^2) scatter.
    """

    automated = True

    def __init__(self, device, touch_noise_mm: float = 0.2, trace_points: int = 80,
                 trace_scatter_mm: float = 0.3, seed: int = 0, log: Callable[[str], None] = _log):
        self.device = device
        self.touch_noise, self.n_trace = float(touch_noise_mm), int(trace_points)
        self.scatter = float(trace_scatter_mm)
        self.rng = np.random.default_rng([seed, 41])
        self.log = log

    def confirm(self, msg: str) -> None:
        self.log(f"{msg} [auto]")

    def touch(self, label: str, point_model_mm: np.ndarray) -> None:
        self.device.pointer_world = (np.asarray(point_model_mm, float)
                                     + self.rng.normal(0.0, self.touch_noise, 3))
        self.log(f"pointer on {label} [auto]")

    def trace_points(self, centerline_model_mm: np.ndarray) -> Iterator[None]:
        """Place the pointer at points along the lumen; yields once the pointer is at each."""
        c = np.asarray(centerline_model_mm, float)
        idx = np.linspace(0, len(c) - 1, self.n_trace).round().astype(int)
        for i in idx:
            self.device.pointer_world = c[i] + self.rng.normal(0.0, self.scatter, 3)
            yield None

    def release(self) -> None:
        self.device.pointer_world = None


def make_operator(plain: dict, rig, log: Callable[[str], None] = _log):
    """HilOperator on rig=hil, a console operator otherwise (``operator_auto=true``: no prompts)."""
    if plain["rig"]["kind"] == "hil":
        oc = dict(plain["rig"]["operator"])
        return HilOperator(rig.bench["tracker_device"], float(oc["touch_noise_mm"]),
                           int(oc["trace_points"]), float(oc["trace_scatter_mm"]),
                           int(plain["seed"]), log)
    return ConsoleOperator(log=log, auto=bool(plain["operator_auto"]))
