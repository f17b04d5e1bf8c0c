# TensorBoard event files in run_dir/tensorboard/<exp_name> (`tensorboard --logdir <run_dir>/tensorboard`);
# needs `pip install -e .[tensorboard]`. The CSV log is written as well.
kind: tensorboard
mode: disabled
project: null
