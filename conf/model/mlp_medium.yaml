# Sequential MLP baseline of paper Table I (layout in parkour_torchrl.modules.MLP_HIDDEN).
defaults:
  - base_mlp
  - _self_

name: mlp_medium
