# lumenseg-servo: the visual-servoing loop on the simulated (default) or the real rig.
# The model is model_path=PATH and the path phantom_id=A|B|C|D (model= and phantom= are config
# groups of other commands: the old shorthands are refused with the new name).
defaults:
  - common
  - rig: sim
  - controller: paper
  - _self_

task: run                # run | centering | navigation (the paper's experiments) | register | report
detector: onnx           # onnx (exported network, deploy.LumenDetector) | oracle (sim ground truth) | darkest (dark-region baseline, deploy.darkest)
model_path: null         # model.onnx or its export folder (detector=onnx)
phantom_id: A            # sim: the paper's paths A (straight), B (left), C (right), D (S-curve)
hue: null                # sim: phantom hue (deg); null = the phantom's default colour
threads: 1               # onnxruntime intra-op threads
backend: auto            # detector=onnx: auto | onnxruntime | openvino (auto: the fastest runtime that passed the export's parity check)
precision: auto          # detector=onnx: auto | fp32 | bf16 | int8
tta: none                # detector=onnx: none | hflip | hvflip, flip test-time augmentation (2x / 4x the inference; deploy.LumenDetector)
dry_run: false           # rig=hardware: check camera, motors and tracker; move nothing
J: null                  # known J_hat [[j11, j12], [j21, j22]] px/rev: skip calibration
out_dir: ${runs_dir}/${name}/servo/${task}
registration: ${runs_dir}/${name}/servo/register/registration.json  # task=register writes; rig experiments read
goal_plane_mm: null      # rig=hardware|hil experiments: goal plane z (mm, mould frame); null = the mould's goal_mm
tracker_metrics:         # navigation metrics from the tracker record (every rig: sim, hil, hardware; ours)
  lowpass_hz: 2.0        # zero-phase Butterworth low-pass (order 2) on the registered tip path
                         # before e_z and the speed metrics; null = raw samples (noise dominates speed)
runs: null               # task=report: an experiment folder (or its telemetry/ folder) to re-analyse
operator_auto: false     # rig=hardware: answer every operator prompt automatically (unattended)
view:                    # the operator's view (servo.view): an MP4 per trial and the live browser page
  video: auto            # <trial>.mp4 / run.mp4 (contour, centre, delta and delta_c circles, state, command): true | false | auto (on for rig=hardware|hil and task=run, off for the sim bench's experiments)
  fps: null              # the MP4's frame rate; null = loop.rate_hz (one frame per control tick: real-time playback)
  live: false            # serve the live page (camera + overlay, state, command, plots of rho / e_z / force, STOP); needs aiohttp (the live extra)
  host: 127.0.0.1        # the live page's bind address; anything but loopback only when set here explicitly
  port: 8765             # the live page's port (0: any free port); the URL and STOP token are printed on the console

register:                # task=register (servo.experiments.registration): EM tracker to mould
  mould: null            # mould geometry YAML; null = configs/mould/<phantom>.yaml
  tool: null             # tracker tool touching the corners; null = rig.tracker.pointer_tool or tool
  samples_per_corner: 20 # tracker samples averaged per corner (0.5 s at 40 Hz)
  trace_s: 20.0          # hardware: seconds recorded while the pointer is traced along the lumen
  corner_weight: null    # weight of each corner in the ICP; null = trace points / 8
  icp_max_iter: 50
  icp_reject_mm: 5.0     # trace points farther than this from the path model are left out
  max_corner_rms_mm: 1.0 # a fit with a larger corner residual RMS is refused
  max_trace_rms_mm: 2.0  # a fit with a larger lumen-trace residual RMS is refused

calibration:             # model-less Jacobian (servo.control.jacobian.CalibrationConfig)
  step_rev: 0.03         # half span of the central difference (rev), > backlash_rev
  backlash_rev: 0.01     # take-up move before measuring (rev)
  speed_rev_s: 0.25      # motor speed limit of the calibration moves (rev/s)
  move_gain_per_s: 7.0   # calibration moves: qdot = gain x position error (1/s; 0.7 of the error per 0.1 s tick)
  settle_s: 0.4
  n_avg: 5               # detections averaged per point
  noise_k: 4.0           # reject motion below noise_k x standard error
  min_motion_px: 2.0
  retries: 2             # doublings of the step after a rejection
  max_cond: 25.0         # cond(J_hat) above this fails calibration
  move_tol_rev: 0.004    # a move is done within this of its target (rev)
  move_timeout_s: 5.0    # a move that takes longer: motor stalled
  max_missing: 20        # consecutive frames without a lumen: calibration fails

loop:                    # servo.loop.types.LoopConfig
  rate_hz: 10.0          # the paper's actuation period 0.1 s
  max_time_s: 400.0
  on_timeout: abort      # abort | done
  insertion: true
  lost_s: 0.3            # misses of fresh frames for this long (s; 3 ticks at 10 Hz) -> LOST
  lost_policy: wait      # wait | retract
  lost_timeout_s: 5.0
  retract_speed: 1.0     # mm/s
  retract_max_mm: 10.0
  stale_frame_s: 1.0     # camera watchdog
  stall_s: 1.5           # stalled-joint check window (s)
  stall_min_qdot: 0.003  # rev/s (mm/s for the stage) commanded throughout the window
  stall_min_motion: 0.01 # rev (mm): commanded motion that must show on the encoders
  stall_ratio: 0.1       # stalled: moved less than this fraction of the commanded motion
  goal_mm: null          # stage goal (mm); the sim rig ends at its goal plane (rig.goal_mm)

experiments:             # task=centering|navigation (servo.experiments.bench)
  trials: null           # per path; null = the paper's (centering 10; navigation A 5, B/C/D 15)
  first_trial: 0         # index of the first trial (seeds follow it): split a protocol over runs
  shard_trials: null     # a shard: trials first_trial .. first_trial + shard_trials - 1 of each path's protocol
                         #   (null: `trials` from first_trial); shards share out_dir, rows/ resumes them
                         #   (servo.experiments.shards): -m experiments.first_trial=0,5 experiments.shard_trials=5
  workers: auto          # (detector, variant, path) groups run at once in spawned processes: auto = one per
                         #   core (rig=sim), N, or 1 = one after another; the results do not depend on it
  paths: [A, B, C, D]    # navigation paths
  detectors: null        # e.g. [oracle, sf, mf, ensemble] (names from models, or onnx = model_path)
  models: {}             # name -> export folder, e.g. {sf: runs/x/sf/export, mf: ..., ensemble: ...}
  variants: null         # controller variants, e.g. [paper, online, continuity, anisotropic, extended]
  max_time_s: null       # per trial; null = 60 s (centering), 400 s (navigation)
  start_offset_px: 320   # centring: initial detected offset at 640 px width (scaled), the paper's
  start_bend_rad: [0.25, 0.6]   # centring: random initial bend (rad, any direction), segment in free space
  start_gap_mm: [2.0, 20.0]     # centring: the tip this far in front of the opening (mould face)
  start_min_area: 0.01   # centring (sim): the lumen covers >= 1 % of the frame at the start (ours: not a
                         #   sliver of pixels in a corner that only the ground truth sees)
  start_tries: 200       # centring: random poses tried per trial before giving up (exit 2)
  rig_start_bend_rev: [0.08, 0.19]  # rig=hardware|hil centring: random bend per motor (rev; model-less, motor units)
  rig_start_stage_mm: [-20.0, -2.0] # rig=hardware|hil centring: stage position (mm; 0 = tip at the opening)
  rig_start_tries: 6     # rig=hardware|hil centring: bends tried (each one a real move) before taking the farthest
  nav_bend_rev: 0.02     # navigation: max random initial bend (rev), tip at the opening z = 0
