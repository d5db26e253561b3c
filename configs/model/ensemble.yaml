# The SF + MF two-branch network: F(x) = sigmoid(mean of the branches' logits) (the paper's F).
#   mode=joint (default, the paper's network): the members' final runs are loaded, then the whole
#     two-branch network is fine-tuned jointly with L_DSC (the usual loop; epoch 0 = the plain
#     average, so the kept best checkpoint is never worse than it on the validation frames).
#   mode=average (ours, the old default): the two members averaged, no training (model=average).
kind: ensemble
mode: joint                  # joint | average
dir: ensemble                # run folder runs/<name>/<dir>/<split> (model=average: average)
filters: [16, 32, 48, 64]    # used only when training from scratch (init_from_members=false)
mf_stem: conv3d
members:
  sf: ${runs_dir}/${name}/sf/${split}
  mf: ${runs_dir}/${name}/mf/${split}
init_from_members: true      # joint: start from the member runs (they must exist); false: from scratch
joint:
  lr_scale: 0.1              # fine-tuning lr = train.lr x lr_scale (members already trained)
  max_epochs: null           # fine-tuning epochs (null: train.max_epochs)
