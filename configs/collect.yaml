# lumenseg-collect: closed-loop data aggregation on the simulated bench (lumenseg/collection/collect.py).
#   lumenseg-collect detector=oracle out=data/loop collect.trials=8
#   lumenseg-collect model_path=runs/x/export/ensemble out=data/loop_x        # an exported network
#   lumenseg-collect task=evaluate model_path=reference                        # closed-loop numbers only
#   lumenseg-collect task=rounds rounds.base_data=data/synth rounds.n=3 name=dagger
# Everything of lumenseg-servo (rig, controller, loop, calibration) applies (model_path=, not model=).
defaults:
  - servo
  - _self_
  - experiment: null         # experiment=reference: the reference recipe's rounds/collect keys

name: collect
task: collect                # collect | evaluate (closed loop, unperturbed, no frames) | rounds
detector: oracle             # oracle (ground truth) | onnx (model_path=PATH, an exported model folder)
out: data/loop               # task=collect: the dataset the visited views are written to
out_dir: ${runs_dir}/${name}/collect   # task=evaluate: closed_loop.json, telemetry/

collect:
  trials: 8                  # trials (one case each); paths and training hues are cycled
  eval_trials: 4             # task=evaluate (and per round): unperturbed trials
  paths: [A, B, C, D]
  hues: null                 # null: the ten training hues (the held-out hue is never collected)
  max_time_s: 60.0           # per trial (s, simulated); the loop stops there (ABORT, kept)
  prefix: loop               # case names <prefix>_<trial> (_<clip> with clip_frames)
  clip_frames: null          # null: a trial is one case; N: keep clips of N consecutive frames...
  clip_every: null           # ... starting every M frames (M >= N; fewer near-duplicate frames)
  centering_trials: 0        # + N centring trials (the paper's centring start: in front of the mould
                             #   face, the lumen near the image edge; path A, no insertion; seeds apart)
  centering_time_s: 6.0      # their length (s, simulated)
  wall_clips: 0              # + N scripted clips turning from the lumen into the wall (lumenseg/collection/wall_views.py)
  wall_frames: 8             # frames per wall clip (the last ones usually show no lumen)
  force: false               # true: collect again although out/collect.json exists
  perturb:                   # what the controller sees, never the labels (pixels at 640 px width)
    start_bend_rev: 0.15     # random initial bend up to this (rev), the tip at the opening
    noise_px: 6.0            # Gaussian noise on the detected centre
    dropout: 0.05            # probability that a detection is dropped (found=False)
    excursion_prob: 0.03     # per frame: start an excursion towards the wall
    excursion_s: 2.0         # its duration (s)
    excursion_px: 120.0      # the offset of the centre the controller servos to

rounds:                      # task=rounds (lumenseg/collection/rounds.py)
  n: 2                       # rounds; round k trains on base + the views collected in rounds < k
  base_data: data/synth      # the scripted-camera dataset (its test_cases stay the held-out set)
  dir: ${runs_dir}/${name}/rounds        # round_<k>/ (runs), data_<k>/ (merged), loop_<k>/ (collected)
  experiment: null           # the training preset of each round, e.g. reference (experiment=reference)
  train_overrides: []        # more overrides of each round's ablation, e.g. "rounds.train_overrides=['train.max_epochs=5']"
  collect_with: model        # model: the round's exported ensemble collects | oracle
  oracle_trials: 0           # > 0: first collect this many perturbed oracle trials, part of round 0's data
