# Hydra's own settings. Run dir: `paths.output_dir` when it is overridden, else the resumed run's
# directory when `resume` is set, else a fresh timestamped one (so `.hydra/` always lands beside the
# checkpoints); each sweep job gets <sweep dir>/<its overrides>, e.g. model=d,seed=1.
run:
  dir: ${undemon_run_dir:${resume},${paths.log_dir}/${task_name}/runs/${now:%Y-%m-%d}_${now:%H-%M-%S}}
sweep:
  dir: ${paths.log_dir}/${task_name}/multiruns/${now:%Y-%m-%d}_${now:%H-%M-%S}
  # undemon.resolvers.job_dir_name: a path in a value becomes one directory name; no overrides: the job number.
  subdir: ${undemon_job_dir:${hydra.job.override_dirname},${hydra.job.num}}
job:
  # Never change the working directory: every path comes from paths.*.
  chdir: false
  config:
    override_dirname:
      # Settings that say where, not what: left out of the job directory's name.
      exclude_keys: [hparams_search, hydra/launcher, paths.log_dir, paths.data_dir, paths.root_dir]
job_logging:
  handlers:
    file:
      filename: ${hydra.runtime.output_dir}/${task_name}.log
