"""The HIL bench's emulated camera sensor: FrameMaker (render + pixel noise) and RenderProcess,
the same in its own process (``rig.camera_render: process``; the default ``thread`` renders in
the camera thread).

A real tip camera costs the rig's computer no CPU; the emulated one renders every frame. In the
bench's process that rendering (numpy, about 10 ms a frame at 320x240 with the pixel noise)
competes with the loop for the cores and for the GIL. Here it runs in a child process at the
bench's priority lowered by ``rig.camera_render_nice`` (10), so it takes mostly the cycles the
loop leaves. The frames and their delivery times are the same (``SimCapture`` delivers each at
its capture time + ``latency_s``) while the render keeps up; when it does not (other jobs on the
cores) frames come late and the loop's ticks find no new frame, so this is opt-in.

Protocol on the child's stdin/stdout (raw bytes, no pickles): at start the child writes
READY; per frame the parent writes REQUEST (frame index, tip position mm (3), rotation (3x3))
and the child replies with a STATUS header (ok, payload bytes) and the BGR image (h x w x 3)
then the lumen mask (h x w) as uint8, or an error message. Closing stdin ends the child.
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np

from servo.rigs.base import RigFault

REQUEST = struct.Struct("<q12d")     # frame index, p (3), R (9, row-major)
STATUS = struct.Struct("<BQ")        # 1 ok / 0 error, payload bytes
READY = b"R"


def read_exact(stream, n: int) -> bytes:
    """Exactly ``n`` bytes of ``stream``; EOFError if it ends first."""
    buf = bytearray()
    while len(buf) < n:
        chunk = stream.read(n - len(buf))
        if not chunk:
            raise EOFError(f"render process: stream ended after {len(buf)} of {n} bytes")
        buf += chunk
    return bytes(buf)


class FrameMaker:
    """Renders frame ``idx`` at pose (p, R) as the bench's camera delivers it: BGR uint8 with
    Gaussian intensity noise (``pixel_noise_std``, 0-255; drawn in frame order from one seeded
    generator) and the lumen mask. The same code runs in the bench's thread or the child."""

    def __init__(self, renderer, world_seed: int, pixel_noise_std: float = 0.0, seed: int = 0):
        self.renderer, self.world_seed = renderer, int(world_seed)
        self.noise = float(pixel_noise_std)
        self.rng = np.random.default_rng([seed, 29])

    def __call__(self, idx: int, p: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        out = self.renderer.render(p, R, seed=self.world_seed, t=idx)
        img = out.image_rgb[:, :, ::-1]
        if self.noise > 0:   # float32 draws: a third of float64's cost (2.6 vs 6.9 ms at 320x240)
            x = self.rng.standard_normal(img.shape, dtype=np.float32)
            x *= np.float32(self.noise)
            x += img
            img = np.clip(x, 0, 255, out=x).astype(np.uint8)
        else:
            img = np.ascontiguousarray(img)
        return img, np.ascontiguousarray(out.mask, dtype=np.uint8)


def frame_maker_from_spec(spec: dict) -> FrameMaker:
    """The FrameMaker of a bench: ``spec`` has phantom_id, hue, seed, camera (Renderer keywords),
    world_seed, pixel_noise_std."""
    from servo.world.phantom import paper_phantom
    from servo.world.render import Renderer

    phantom = paper_phantom(str(spec["phantom_id"]), hue=spec["hue"], seed=int(spec["seed"]))
    return FrameMaker(Renderer(phantom, **dict(spec["camera"])), int(spec["world_seed"]),
                      float(spec["pixel_noise_std"]), int(spec["seed"]))


class RenderProcess:
    """The parent's side: starts the child (``python -m servo.rigs.hil_render SPEC``) and renders
    through it; ``__call__`` has FrameMaker's signature. RigFault when the child does not start
    within ``start_timeout_s`` or dies."""

    def __init__(self, spec: dict, width: int, height: int, nice: int = 10,
                 start_timeout_s: float = 60.0):
        self.w, self.h = int(width), int(height)
        root = str(Path(__file__).resolve().parents[2])   # the folder holding servo/
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            [root, *filter(None, [os.environ.get("PYTHONPATH")])]), OMP_NUM_THREADS="1",
            OPENBLAS_NUM_THREADS="1")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "servo.rigs.hil_render", json.dumps({**spec, "nice": int(nice)})],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
            bufsize=0)
        import select

        r, _, _ = select.select([self.proc.stdout], [], [], start_timeout_s)
        if not r or self.proc.stdout.read(1) != READY:
            err = self._stop()
            raise RigFault(f"rig.camera_render=process: the render process did not start within "
                           f"{start_timeout_s:g} s: {err or 'no output'}")

    def __call__(self, idx: int, p: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        try:
            self.proc.stdin.write(REQUEST.pack(int(idx), *np.asarray(p, float).ravel(),
                                               *np.asarray(R, float).ravel()))
            ok, n = STATUS.unpack(read_exact(self.proc.stdout, STATUS.size))
            payload = read_exact(self.proc.stdout, n)
        except (OSError, EOFError, ValueError) as e:   # ValueError: the pipe closed by close()
            raise RigFault(f"rig.camera_render=process: the render process died ({e}): "
                           f"{self._stop()}") from e
        if not ok:
            raise RuntimeError(payload.decode("utf-8", "replace"))
        a = np.frombuffer(payload, np.uint8)
        k = self.h * self.w
        return a[:3 * k].reshape(self.h, self.w, 3), a[3 * k:].reshape(self.h, self.w)

    def _stop(self) -> str:
        """End the child (stdin closed, then killed after 2 s); the tail of its stderr."""
        for f in (self.proc.stdin,):
            try:
                f.close()
            except OSError:
                pass
        try:
            self.proc.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        err = self.proc.stderr.read().decode("utf-8", "replace").strip().splitlines()
        for f in (self.proc.stdout, self.proc.stderr):
            f.close()
        return err[-1] if err else ""

    def close(self) -> None:
        if not self.proc.stdout.closed:
            self._stop()


def serve(spec: dict, stdin, stdout) -> None:
    """The child's loop: READY, then one reply per REQUEST until stdin ends."""
    make = frame_maker_from_spec(spec)
    stdout.write(READY)
    stdout.flush()
    while True:
        try:
            req = read_exact(stdin, REQUEST.size)
        except EOFError:
            return
        idx, *v = REQUEST.unpack(req)
        try:
            img, mask = make(idx, np.asarray(v[:3]), np.asarray(v[3:]).reshape(3, 3))
            payload = img.tobytes() + mask.tobytes()
            stdout.write(STATUS.pack(1, len(payload)) + payload)
        except Exception as e:  # a failed render: the parent's camera reports a failed grab
            msg = f"{type(e).__name__}: {e}".encode()
            stdout.write(STATUS.pack(0, len(msg)) + msg)
        stdout.flush()


def main() -> None:
    spec = json.loads(sys.argv[1])
    os.nice(int(spec.get("nice", 0)))   # the bench's nice + this (the kernel caps it at 19)
    serve(spec, sys.stdin.buffer, sys.stdout.buffer)


if __name__ == "__main__":
    main()
