# lumenseg-train: train an SF / MF model, or assemble (or train) the SF+MF ensemble.
#   lumenseg-train model=sf data.root=data/synth name=demo
#   lumenseg-train model=ensemble name=demo          # fine-tunes runs/demo/{sf,mf}/final jointly
#   lumenseg-train model=average name=demo           # their plain average, no training
defaults:
  - common
  - model: sf
  - data: default
  - optim: adam
  - _self_
  - experiment: null         # experiment=paper: a preset that must override this file, so it comes last

split: final                 # final | fold_0 .. fold_<n_folds-1>  (from runs/<name>/splits.json)
run_dir: ${runs_dir}/${name}/${oc.select:model.dir,${model.kind}}/${split}  # model.dir: ensemble | average
resume: auto                 # auto: continue from run_dir/checkpoint_latest.pt if present | never
force: false                 # true: retrain even if run_dir already holds a finished run
device: auto                 # auto | cpu | cuda | cuda:N
threads: null                # torch intra-op CPU threads (null: torch default)
deterministic: true          # torch.use_deterministic_algorithms (warn_only) + cudnn deterministic
threshold: 0.5               # probability threshold of the hard DSC and of exported models

train:
  max_epochs: 100
  batch_size: 8
  lr: 1.0e-3
  early_stopping_patience: 15  # epochs without a better val DSC before stopping
  amp: auto                    # auto: bf16 autocast on CUDA and on CPUs with AVX512-BF16/AMX, fp32 elsewhere | true | false
  channels_last: auto          # auto: channels_last where amp=auto picks bf16 | true | false
  compile: false               # true: torch.compile the model (about 1-2 min of compilation per run and batch shape; on CPU a C++ compiler): docs/training.md "Throughput"
  grad_clip: 0.0               # max gradient norm (0: off)
  limit_train_batches: null    # debug/benchmark: at most N batches per epoch
  progress: true               # tqdm bar per epoch (rank 0 only)
  tensorboard: false           # write run_dir/tb/ when tensorboard is installed
  init_from: null              # fine-tune: a checkpoint, a run folder, runs/<name>, or reference
  freeze_encoder_epochs: 0     # with init_from: encoder (and MF stem) frozen for the first N epochs
  dist_backend: auto           # torchrun: auto (nccl on CUDA, gloo on CPU) | gloo | nccl

loss:
  name: dice                   # dice | bce_dice
  smooth: 1.0                  # s in DSC = (2TP + s) / (2TP + FP + FN + s); see lumenseg.losses
  bce_weight: 0.5              # bce_dice only: w BCE + (1 - w) Dice
