# lumenseg-synth: render a synthetic dataset (frames + lumen masks) from the simulated world.
#   lumenseg-synth out=data/synth cases=12 frames=60 seed=0
#   lumenseg-synth montage_only=true                  # only (re)write docs/img/samples.png
defaults:
  - common
  - camera: default
  - endoscope: default       # video-endoscope look (servo/world/endoscope.py); share 0: off
  - phantom: default
  - /robot@robot: default    # used by trajectory.mode=robot
  - _self_

name: synth
prefix: synth                # case names <prefix>_<i> (distinct prefixes let datasets be merged)
out: data/synth              # dataset folder (dataset.json + one folder per case)
cases: 12                    # number of cases (camera trajectories)
frames: 60                   # frames per case (consecutive video frames)
test_cases: 2                # the last N cases show the held-out hue; listed in dataset.json "test_cases"
fps: 10                      # frame rate recorded in case.json (s between frames = 1/fps)
montage: false               # also write the README montage (montage_path) after the dataset
montage_only: false          # write only the montage, no dataset
montage_path: docs/img/samples.png
border:                      # a real scope's black field-of-view border (camera.border), drawn per case
  share: 0.25                # fraction of the cases rendered with a border (never lumen in the masks)
  kinds: [circle, octagon]
  radius: [0.72, 0.95]       # uniform, fraction of half the image diagonal
realism:                     # servo/world/realism.py effects for real frames (docs/world.md), drawn once per case
  share: 0.25                # fraction of the cases with them (0: plain renders)
  params: {}                 # per-effect probabilities (servo.world.realism.Realism), e.g. {tool: 0.3}
align:                       # appearance alignment of the endoscope-look cases to unlabelled real frames
  method: none               # none | fda | colour (lumenseg/data/align.py)
  share: 0.5                 # fraction of the look cases aligned (one real frame per case)
  frames: null               # glob of real frames: the TUNING split only, never held-out frames
  beta: [0.002, 0.01]         # fda: half-size of the swapped low-frequency square, fraction of min(H, W)
wall_cases:                  # endoscope-look cases that turn into the wall close up and stay there
                             #   (ours: a scope against the mucosa; most of their frames show no lumen)
  share: 0.0                 # fraction of the look cases (0: none; plain cases never)
  angle_deg: [55.0, 95.0]    # final angle of the view from the tube axis (uniform)
  max_offset: 0.7            # camera offset towards the wall, fraction of the radius
  turn: 0.35                 # fraction of the frames spent turning; the rest dwell
  drift_mm: 8.0              # drift along the tube while dwelling (up to, mm)
  wobble_deg: 8.0            # angle wobble while dwelling (deg)
trajectory:                  # camera motion along the phantom (servo/world/trajectory.py)
  mode: free                 # free: the camera trajectory below | robot: the simulated robot's views
                             #   (insertion steered by a noisy ground-truth centring loop)
  start_mm: [-30.0, 20.0]    # arc length from the opening where the case starts (uniform; < 0: in front
                             #   of the mould face, so the views include the face and the mouth)
  advance_mm: [50.0, 110.0]  # insertion over the case (uniform range), with stop-and-go speed
  wobble_mm: 1.5             # lateral offset amplitude of the camera from the centreline
  tilt_deg: 25.0             # bending (yaw/pitch) amplitude of the view direction
  roll_deg: 25.0             # roll amplitude about the view axis
  wall_approach_prob: 0.4    # probability that a case contains an approach to the wall
  wall_offset_mm: 3.5        # lateral offset at the closest approach
  wall_tilt_deg: 60.0        # extra tilt towards the wall at the closest approach (lumen may leave the view)
