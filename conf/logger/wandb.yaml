# Weights & Biases, offline by default (no network): `logger.mode=online` to sync.
# The CSV log is written as well, next to the W&B run, in the run directory.
defaults:
  - base_logger
  - _self_

kind: wandb
mode: offline
project: parkour_torchrl
