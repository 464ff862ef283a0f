# @package _global_
# Debugging runs (lightning-hydra-template's `debug` group): `python train.py debug=default` and the other
# options of this group build on it. Runs go to logs/debug/, the undemon loggers print DEBUG messages,
# data loads in the main process (breakpoints work), anomaly detection is on, the run is a few steps.
task_name: debug
tags: [debug]

data:
  num_workers: 0
  pin_memory: false

trainer:
  max_steps: 10
  val_check_interval: 5
  log_every_n_steps: 1
  num_sanity_val_steps: 1
  detect_anomaly: true
  accelerator: cpu
  devices: 1

hydra:
  job_logging:
    loggers:
      undemon:
        level: DEBUG
