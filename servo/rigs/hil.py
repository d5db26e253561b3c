"""``rig=hil``: the real hardware code path against emulated devices backed by the simulated world.

What is real (the code that runs on the lab's rig): ``HardwareRig``, the serial client
(``MotorLink`` over a pseudo-terminal, docs/rig-protocol.md), the camera thread
(``CameraThread``), the tracker wrapper (``EMTracker``) and the firmware watchdog.
What is emulated, all on one bench clock (``ScaledClock``; ``time_scale`` bench seconds per wall
second, 1 = real time):

- the motor controller: ``SimFirmware`` (the protocol emulator) answers every request at once
  with the latest encoders, as a real firmware does; its motors are the simulated robot
  (servo.world.world.SimWorld: actuator dynamics, backlash, dead zone, wall contact), stepped by a
  physics thread every ``dt_phys_s`` of bench time with the velocities the firmware had
  commanded over that step (a command, a stop or the watchdog's trip takes effect at its bench
  time, splitting the step). A physics step that falls behind the bench clock never delays a
  reply: the encoders are then older, and the lag (bench s) is in the telemetry (``phys_lag_s``)
  and, worst case, in the line the bench logs when it closes;
- the camera: ``SimCapture`` (a cv2.VideoCapture stand-in) renders the tip view at ``camera_fps``,
  each frame showing the pose ``latency_s`` before it is delivered (rendered within that window,
  in the camera thread or, ``camera_render: process``, in a child process: servo/rigs/hil_render.py);
- the EM tracker: ``SimTrackerDevice`` (an NDITracker stand-in) reports, at ``tracker.rate_hz``
  (40 Hz, the NDI Aurora's), tool 0 = the robot tip and tool 1 = a pointer, in its own frame: a
  hidden random rigid transform of the world (seeded by ``tracker.seed``) plus Gaussian noise of
  ``tracker.noise_mm`` per axis (0.28 mm, i.e. 0.48 mm RMS in 3-D, the Aurora's specified
  position accuracy).

Ground truth (lumen mask, e_mm, wall contact) is offered for detector=oracle and for comparison;
the registration and the experiments never use it.
"""

from __future__ import annotations

import math
import sys
import threading
from collections import deque
from collections.abc import Mapping

import numpy as np

from deploy.plumbing.config import check_keys
from servo.rigs.camera import CameraThread
from servo.rigs.hardware import HardwareRig
from servo.rigs.hil_firmware import FirmwareServer, HilWorld, ScaledClock, SimFirmware
from servo.rigs.hil_render import FrameMaker, RenderProcess
from servo.rigs.motors import MotorLink
from servo.rigs.ndi import EMTracker
from servo.world.phantom import paper_phantom
from servo.world.render import Renderer
from servo.world.robot import Robot, RobotParams
from servo.world.world import SimWorld

HIL_KEYS = {"kind", "robot", "camera", "q0", "dt_phys_s", "dt_phys_max_s", "latency_s",
            "pixel_noise_std", "camera_fps", "camera_render", "camera_render_nice", "time_scale",
            "motors", "tracker", "goal_mm", "oracle_noise_px", "operator"}
CAMERA_RENDER = ("process", "thread")



class SimCapture:
    """cv2.VideoCapture stand-in: frame j is captured at ``t_j - latency_s`` (the pose then) and
    delivered by ``read()`` at ``t_j`` on the bench clock, ``fps`` frames a second, like a camera
    with a fixed latency. ``make_frame(idx, p, R) -> (bgr, mask)`` renders it (FrameMaker in
    this thread, or RenderProcess: another process) between its capture and its delivery; a
    render that ends after ``t_j`` delivers the frame late (when it ends)."""

    def __init__(self, hw: HilWorld, make_frame, fps: float = 30.0, latency_s: float = 0.05):
        self.hw, self.period, self.latency = hw, 1.0 / float(fps), float(latency_s)
        self.make_frame = make_frame
        self.next_t = hw.clock() + self.latency
        self.closed = False
        self.last_error: str | None = None
        self.late = 0                       # frames whose render ended after their delivery time
        self._lock = threading.Lock()
        self._masks: deque = deque(maxlen=8)

    def isOpened(self) -> bool:  # cv2's name
        return not self.closed

    def set(self, prop, val) -> bool:
        return False

    def read(self):
        if self.closed:
            return False, None
        clock = self.hw.clock
        t_deliver = self.next_t
        t_capture = t_deliver - self.latency
        if clock() < t_capture:
            clock.sleep_until(t_capture)
        self.next_t = max(t_deliver + self.period, clock() - self.period + self.latency)
        w = self.hw.world
        with self.hw.lock:
            p, R = self.hw.pose_at(t_capture)
            idx = w.frame
            w.frame += 1
        try:
            img, mask = self.make_frame(idx, p, R)
        except Exception as e:  # a failed grab, as a real camera reports it: the thread goes on
            self.last_error = f"{type(e).__name__}: {e}"
            return False, None
        if clock() < t_deliver:
            clock.sleep_until(t_deliver)
        else:
            self.late += 1
        with self._lock:
            self._masks.append((img, mask))
        return True, img

    def mask_of(self, frame) -> np.ndarray | None:
        """Ground-truth lumen mask of a frame this capture delivered (None if unknown)."""
        with self._lock:
            for f, m in reversed(self._masks):
                if f is frame:
                    return m
        return None

    def release(self) -> None:
        self.closed = True
        close = getattr(self.make_frame, "close", None)
        if callable(close):
            close()


def random_rigid(seed: int, max_translation_mm: float = 300.0) -> tuple[np.ndarray, np.ndarray]:
    """A random rotation (uniform) and translation (uniform in a cube) - the hidden transform."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng([int(seed), 31])
    R = Rotation.random(random_state=int(rng.integers(2**31))).as_matrix()
    t = rng.uniform(-max_translation_mm, max_translation_mm, 3)
    return R, t


class SimTrackerDevice:
    """NDITracker stand-in: tool 0 the robot tip, tool 1 a pointer (``pointer_world`` mm, or None).

    Poses are x_tracker = R x_world + t (+ N(0, noise_mm^2) per axis), refreshed at ``rate_hz``
    (sample and hold between refreshes), as 4x4 matrices; a missing tool is all NaN (like the
    library's).
    """

    def __init__(self, hw: HilWorld, R: np.ndarray, t: np.ndarray, noise_mm: float = 0.28,
                 rate_hz: float = 40.0, seed: int = 0):
        self.hw, self.R, self.t = hw, np.asarray(R, float), np.asarray(t, float)
        self.noise, self.rate = float(noise_mm), float(rate_hz)
        self.rng = np.random.default_rng([seed, 37])
        self.pointer_world: np.ndarray | None = None
        self._n: int | None = None
        self._frame = None
        self._lock = threading.Lock()

    def start_tracking(self) -> None:
        pass

    def stop_tracking(self) -> None:
        pass

    def close(self) -> None:
        pass

    def _matrix(self, p_world, R_world) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.R @ R_world
        T[:3, 3] = self.R @ p_world + self.t + self.rng.normal(0.0, self.noise, 3)
        return T

    def get_frame(self):
        n = int(math.floor(self.hw.clock() * self.rate))
        with self._lock:
            if n != self._n:
                t_s = n / self.rate
                p, R = self.hw.pose_at(t_s)
                tip = self._matrix(p, R)
                ptr = (np.full((4, 4), np.nan) if self.pointer_world is None
                       else self._matrix(np.asarray(self.pointer_world, float), np.eye(3)))
                self._n = n
                self._frame = ([0, 1], [t_s, t_s], [n, n], [tip, ptr], [0.0, 0.0])
            return self._frame


class HilTracker(EMTracker):
    """The real EMTracker wrapper around the simulated device (no NDI library needed)."""

    def __init__(self, device: SimTrackerDevice, tool: int = 0,  # no super(): no NDI
                 max_range_mm: float = 2000.0):
        self.dev = device
        self.dev.start_tracking()
        self.tool = int(tool)
        self.max_range_mm = float(max_range_mm)


class HilRig(HardwareRig):
    """HardwareRig on the bench clock, plus the simulated world's ground truth."""

    def __init__(self, camera, motors, tracker, goal_mm, bench: dict):
        super().__init__(camera, motors, tracker, goal_mm)
        self.clock = bench["clock"]
        self.bench = bench
        self.world = bench["hw"].world
        self._frame = None

    def read_frame(self):
        t, f = super().read_frame()
        self._frame = f
        return t, f

    def ground_truth_mask(self) -> np.ndarray | None:
        return self.bench["capture"].mask_of(self._frame)

    def telemetry(self) -> dict:
        out = super().telemetry()
        with self.bench["hw"].lock:
            out.update(e_mm=self.world.tip_error_mm(), contact=bool(self.world.in_contact))
        out["phys_lag_s"] = float(self.bench["firmware"].lag_s)
        return out

    def centerline(self, n: int = 400) -> np.ndarray:
        """Ground-truth centreline (world frame), for comparison only."""
        z_max = float(self.goal_mm) if self.goal_mm is not None else 130.0
        return self.world.phantom.centerline_points(n, 0.0, z_max)

    def close(self) -> None:
        try:
            super().close()
        finally:
            self.bench["server"].close()       # and the physics thread
            st = self.bench["firmware"].stats()
            print(f"[servo] hil bench: {st['steps']} physics steps of "
                  f"{self.bench['hw'].dt * 1e3:.0f} ms (bench; {st['long_steps']} longer, "
                  f"catching up), {st['step_wall_ms']:.1f} ms wall each; worst encoder lag "
                  f"{st['worst_lag_s']:.3f} s (bench)"
                  + (f"; physics failed: {st['error']}" if st["error"] else ""),
                  file=sys.stderr, flush=True)


def open_hil(rig_cfg: Mapping, phantom_id: str = "A", hue: float | None = None,
             seed: int = 0) -> HilRig:
    """Build the bench (world, firmware on a pty, camera, tracker) and open HardwareRig on it."""
    cfg = check_keys(rig_cfg, HIL_KEYS, "rig (hil)")
    if cfg["camera_render"] not in CAMERA_RENDER:
        raise ValueError(f"rig.camera_render={cfg['camera_render']!r}: expected one of "
                         f"{list(CAMERA_RENDER)}")
    nice = cfg["camera_render_nice"]
    if isinstance(nice, bool) or not isinstance(nice, int) or not 0 <= nice <= 19:
        raise ValueError(f"rig.camera_render_nice={nice!r}: expected an integer in [0, 19]")
    phantom = paper_phantom(str(phantom_id), hue=hue, seed=seed)
    robot = Robot(RobotParams.from_dict(dict(cfg["robot"]), "rig.robot"), seed=seed)
    renderer = Renderer(phantom, **dict(cfg["camera"]))
    world = SimWorld(phantom, robot, renderer, seed=seed)
    if cfg["q0"] is not None:
        world.reset(np.asarray(cfg["q0"], dtype=float))
    clock = ScaledClock(float(cfg["time_scale"]))
    hw = HilWorld(world, clock, float(cfg["dt_phys_s"]))
    m = dict(cfg["motors"])
    fw = SimFirmware(hw, int(m["watchdog_ms"]),
                     stage_range_mm=(min(0.0, float(robot.params.stage_min_mm)),
                                     float(robot.params.stage_stroke_mm)),
                     max_step_s=float(cfg["dt_phys_max_s"]))
    tc = dict(cfg["tracker"])
    R, t = random_rigid(int(tc["seed"]), float(tc["max_translation_mm"]))
    device = SimTrackerDevice(hw, R, t, float(tc["noise_mm"]), float(tc["rate_hz"]), seed)
    server = FirmwareServer(fw)
    fw.start()                                  # the physics thread; server.close() stops it
    camera = capture = None
    try:
        if cfg["camera_render"] == "process":
            spec = {"phantom_id": str(phantom_id), "hue": hue, "seed": seed,
                    "world_seed": world.seed, "camera": dict(cfg["camera"]),
                    "pixel_noise_std": float(cfg["pixel_noise_std"])}
            make = RenderProcess(spec, renderer.width, renderer.height, nice)
        else:
            make = FrameMaker(renderer, world.seed, float(cfg["pixel_noise_std"]), seed)
        capture = SimCapture(hw, make, float(cfg["camera_fps"]), float(cfg["latency_s"]))
        bench = {"clock": clock, "hw": hw, "firmware": fw, "server": server, "capture": capture,
                 "tracker_device": device, "R_tracker_world": R, "t_tracker_world": t,
                 "pointer_tool": int(tc["pointer_tool"])}
        camera = CameraThread("hil", capture_factory=lambda _src: capture, clock=clock,
                              open_timeout_s=5.0)
        motors = MotorLink(server.port, int(m["baudrate"]), float(m["timeout_s"]))
        motors.set_watchdog(int(m["watchdog_ms"]))
        tracker = HilTracker(device, int(tc["tool"])) if tc["enabled"] else None
        return HilRig(camera, motors, tracker, cfg["goal_mm"], bench)
    except BaseException:
        if camera is not None:
            camera.close()
        if capture is not None:
            capture.release()
        server.close()
        raise
