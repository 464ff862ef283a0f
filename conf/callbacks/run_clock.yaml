# @package callbacks
# CPU and wall seconds of the fit at every validation (time/cpu_seconds, time/wall_seconds), so the val
# metrics can be read against what they cost (benchmarks/time_to_quality.py).
run_clock:
  _target_: undemon.callbacks.RunClock
