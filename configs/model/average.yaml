# The plain average of the SF and MF members, without training (ours; the ablation's "average").
#   lumenseg-train model=average name=demo   -> runs/demo/average/final
defaults:
  - ensemble
  - _self_
mode: average
dir: average
