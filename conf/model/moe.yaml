# Sparse MoE actor (paper Table I): Linear 512, Linear 256, MoE 256->256 (top 4 of 16), Linear 256.
# MoEModelConfig's defaults (base_moe: parkour_torchrl/utils/recipe_config.py), where each field is described.
defaults:
  - base_moe
  - _self_
