# TensorBoard event files in run_dir/tensorboard/<exp_name> (`tensorboard --logdir <run_dir>/tensorboard`);
# needs `pip install -e .[tensorboard]`. The CSV log is written as well.
defaults:
  - base_logger
  - _self_

kind: tensorboard
