# Hardware-in-the-loop bench (servo.rigs.hil): the real HardwareRig code path (serial client on a
# pseudo-terminal, camera thread, EMTracker wrapper, firmware watchdog) against emulated devices
# backed by the simulated world (robot and camera from configs/robot, configs/camera).
defaults:
  - /robot@robot: default
  - /camera@camera: default
  - _self_
kind: hil
time_scale: 1.0          # bench seconds per wall second (1 = real time; tests run faster)
dt_phys_s: 0.02          # world step (s, bench) of the emulated firmware's physics thread
dt_phys_max_s: 0.1       # a physics thread behind the bench clock catches up in steps up to this long
camera_fps: 30.0         # emulated camera frame rate (bench clock)
latency_s: 0.05          # a frame shows the pose this long before it is delivered (s)
camera_render: thread    # thread: the emulated camera renders in the camera thread; process: in a child
                         # process at lower priority (no GIL, fewer cycles taken from the loop, but under
                         # load its frames come late: docs/results/speed.md, 2026-12-22)
camera_render_nice: 10   # process only: the child's nice = the bench's + this (0-19; capped at 19)
pixel_noise_std: 2.0     # Gaussian intensity noise on the frame (0-255)
motors:
  baudrate: 115200
  timeout_s: 0.5         # reply timeout per request (wall clock)
  watchdog_ms: 300       # firmware watchdog (bench clock)
tracker:
  enabled: true
  tool: 0                # tool 0: the robot tip
  pointer_tool: 1        # tool 1: the pointer the (automated) operator touches the corners with
  rate_hz: 40.0          # NDI Aurora update rate
  noise_mm: 0.28         # Gaussian noise per axis (0.48 mm RMS in 3-D: the Aurora's accuracy)
  seed: 7                # the hidden tracker-from-world transform (random rotation, translation)
  max_translation_mm: 300.0
operator:                # the automated operator of task=register (hil only)
  touch_noise_mm: 0.2    # how far from the true corner the pointer is placed (per axis, std)
  trace_points: 80       # points placed along the lumen for the ICP
  trace_scatter_mm: 0.3  # lateral scatter of those points about the centreline (per axis, std)
goal_mm: 130.0           # task=run: stage travel (mm) at which the run is DONE (as on hardware)
q0: [0.0, 0.0, 0.0]      # initial joints of the simulated robot [rev, rev, mm]
oracle_noise_px: 0.0     # detector=oracle: Gaussian noise (px) on the ground-truth centre
