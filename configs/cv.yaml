# lumenseg-cv: case-grouped k-fold cross-validation of SF and MF over learning rate x batch size.
#   lumenseg-cv name=demo data.root=data/synth                        # the whole grid, one job after another
#   lumenseg-cv name=demo 'cv.lr=[1e-3,1e-4]' 'cv.batch_size=[8]' hydra/launcher=joblib   # in parallel
#   lumenseg-cv name=paper experiment=paper hydra/launcher=slurm        # SLURM (pip install .[slurm])
#   lumenseg-cv name=demo aggregate=true                               # only rebuild cv/summary.json
# Every (model, lr, batch size, fold) is one Hydra job writing
# runs/<name>/cv/<model>/lr<lr>_bs<bs>/fold_<k>/ (a train run folder + cv_result.json).
# _self_ comes FIRST on purpose: train (which starts with common) and its experiment preset are
# merged after it, so a preset (configs/experiment/*.yaml) can set cv.* and it wins.
defaults:
  - _self_
  - train

cv:
  models: [sf, mf]             # the ensemble is not cross-validated: it is assembled from SF + MF
  lr: [1.0e-3, 1.0e-4, 1.0e-5]
  batch_size: [4, 8, 16]
  folds: [0, 1, 2]             # fold indices of runs/<name>/splits.json (data.split.n_folds of them)

fold: 0                        # set per job by the sweep
aggregate: false               # true: do not train, only write cv/summary.json and cv/table.md

hydra:
  sweeper:
    params:                    # the grid; command-line sweeps (e.g. fold=0) take precedence
      model: ${csv:${cv.models}}
      train.lr: ${csv:${cv.lr}}
      train.batch_size: ${csv:${cv.batch_size}}
      fold: ${csv:${cv.folds}}
  callbacks:
    cv_aggregate:
      _target_: lumenseg.evaluation.cv.AggregateCallback
