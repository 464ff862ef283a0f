# Every path the run reads or writes comes from here.
# Project root: $UNDEMON_ROOT (the root train.py sets it to its own folder), else the working directory.
root_dir: ${oc.env:UNDEMON_ROOT,.}
# Datasets (the synthetic world is generated under data_dir/synthetic/<preset>).
data_dir: ${paths.root_dir}/data
# Runs: log_dir/<task_name>/runs/<date>_<time>, sweeps: log_dir/<task_name>/multiruns/<date>_<time>/<job>.
log_dir: ${paths.root_dir}/logs
# This run's directory (Hydra's run or sweep-job dir): metrics.json, checkpoints/, tensorboard/, .hydra/.
# Overriding it (paths.output_dir=DIR) moves Hydra's run dir there too (conf/hydra/default.yaml).
output_dir: ${hydra:runtime.output_dir}
