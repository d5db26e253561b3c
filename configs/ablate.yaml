# lumenseg-ablate: the paper's whole protocol, skipping what is already done:
#   splits -> cross-validation (SF, MF over cv.lr x cv.batch_size, case-grouped folds)
#   -> retrain SF and MF on the final 70/30 split with the chosen hyperparameters
#   -> the ensemble (the paper's two-branch network: the members fine-tuned jointly with L_DSC,
#      at the MF's chosen lr x model.joint.lr_scale) and the plain average of the members (ours)
#   -> evaluate SF, MF, ensemble, average on the test cases -> runs/<name>/evaluation/report.md
#   lumenseg-ablate name=demo data.root=data/synth 'cv.lr=[1e-3]' 'cv.batch_size=[8]' train.max_epochs=5
#   lumenseg-ablate experiment=paper data.root=data/synth     # the paper's grid and 256 px (GPU)
# Keys: everything of cv.yaml (cv.*, train.*, data.*, model.*) and evaluate.* (configs/evaluation/),
# plus ablate.* below. On a CPU the CV jobs and the SF/MF retraining run side by side, one per
# `threads` cores (ablate.parallel); on a cluster first run `lumenseg-cv ... hydra/launcher=slurm`
# with the same overrides: ablate then skips them.
defaults:
  - _self_
  - evaluation: default
  - cv

ablate:
  cv: true                     # false: no CV; retrain with train.lr / train.batch_size as given
  final_max_epochs: null       # epochs of the final retraining (null: train.max_epochs)
  force_evaluate: false        # true: re-run the evaluation even if its checkpoints did not change
  parallel: auto               # training jobs at once: auto = cores // threads on CPU (1 on CUDA or without threads) | N
  average: true                # also build and evaluate the untrained average (runs/<name>/average)
