# @package callbacks
# One bar over the run's optimizer steps with the ETA of the whole run and the latest validation metric;
# when stdout is not a terminal (SLURM, nohup, CI) a plain line every every_n_seconds instead
# (step, loss, it/s, ETA). Either way one summary line per validation in the log (undemon.progress.StepProgress).
progress_bar:
  _target_: undemon.progress.StepProgress
  mode: auto            # auto | bar | lines
  every_n_seconds: 30
  metric: ${undemon_val_monitor:${data.dataset._target_}}
