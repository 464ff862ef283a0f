# Hydra's own settings. Run dir: the resumed run's directory when `resume` is set, else a fresh
# timestamped one; each sweep job gets <sweep dir>/<job number>.
run:
  dir: ${undemon_run_dir:${resume},${paths.log_dir}/${task_name}/runs/${now:%Y-%m-%d}_${now:%H-%M-%S}}
sweep:
  dir: ${paths.log_dir}/${task_name}/multiruns/${now:%Y-%m-%d}_${now:%H-%M-%S}
  subdir: ${hydra.job.num}
job:
  # Never change the working directory: every path comes from paths.*.
  chdir: false
job_logging:
  handlers:
    file:
      filename: ${hydra.runtime.output_dir}/${task_name}.log
