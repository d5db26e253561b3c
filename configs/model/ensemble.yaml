# SF + MF ensemble: sigmoid(mean of the members' logits).
# Default: assembled without training from two finished runs (their checkpoint_final.pt).
kind: ensemble
filters: [16, 32, 48, 64]    # used only when training end to end from scratch (no member runs)
mf_stem: conv3d
members:
  sf: ${runs_dir}/${name}/sf/${split}
  mf: ${runs_dir}/${name}/mf/${split}
train_end_to_end: false      # true: train the assembled ensemble further (or from scratch) with the usual loop
init_from_members: true      # end to end: start from the member runs when they exist
