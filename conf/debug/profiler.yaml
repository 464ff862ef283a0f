# @package _global_
# Where the time goes: Lightning's SimpleProfiler over a short run, its report written to
# <run dir>/fit-profile.txt (and test-profile.txt). `python train.py debug=profiler`
# (trainer.profiler.filename=null prints it instead; `advanced` is lightning.pytorch.profilers.AdvancedProfiler).
defaults:
  - default

trainer:
  max_steps: 20
  val_check_interval: 20
  detect_anomaly: false   # it would dominate the profile
  profiler:
    _target_: lightning.pytorch.profilers.SimpleProfiler
    dirpath: ${paths.output_dir}
    filename: profile
