# CSV only: run_dir/csv/<exp_name>/scalars/<metric>.csv, one "iteration,value" line each.
# LoggerConfig's defaults (base_logger: parkour_torchrl/utils/recipe_config.py).
defaults:
  - base_logger
  - _self_
