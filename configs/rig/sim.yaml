# The simulated rig (servo.rigs.simulated.SimRig): robot and camera from configs/robot, configs/camera
# (shared with lumenseg-synth), plus the camera non-idealities of the rig.
defaults:
  - /robot@robot: default
  - /camera@camera: default
  - /phantom@phantom: default  # its wall: contact parameters (the other keys are lumenseg-synth's)
  - _self_
kind: sim
dt_phys_s: 0.025         # world step (s; 40 Hz, the tracker rate); the robot sub-steps internally
latency_s: 0.05          # a frame shows the pose this long ago (s)
pixel_noise_std: 2.0     # Gaussian intensity noise on the frame (0-255), independent of detection
drop_prob: 0.0           # probability that no new frame arrives at a control tick
goal_mm: 130.0           # goal plane z (mm from the phantom opening, perpendicular to the stage)
q0: [0.0, 0.0, 0.0]      # initial joints [rev, rev, mm]: straight, tip at the opening z = 0
tracker_hz: 40.0         # tip pose record (the paper's NDI Aurora rate), separate from the control rate
tracker_noise_mm: 0.28   # EM-like Gaussian noise per axis on the recorded tip (mm; the HIL tracker's 0.28); 0 = a clean record
oracle_noise_px: 0.0     # detector=oracle: Gaussian noise (px) on the ground-truth centre
