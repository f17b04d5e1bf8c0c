# CSV only: run_dir/csv/<exp_name>/scalars/<metric>.csv, one "iteration,value" line each.
kind: csv
mode: disabled
project: null
