# @package _global_
# Overfit one batch (Lightning's overfit_batches, also used for validation): the loss must fall towards 0,
# else the model or the data pipeline is broken. `python train.py debug=overfit`.
defaults:
  - default

trainer:
  overfit_batches: 1
  max_steps: 60
  val_check_interval: 20
  detect_anomaly: false   # 60 steps: anomaly detection would cost more than the run

data:
  augment:
    enabled: false   # the same pixels every step
