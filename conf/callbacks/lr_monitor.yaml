# @package callbacks
# https://lightning.ai/docs/pytorch/stable/api/lightning.pytorch.callbacks.LearningRateMonitor.html
# Logs the learning rate of each parameter group (one per net) so the paper's halvings at 3/5 and 4/5
# of the steps are visible, as the tags lr/dispnet, lr/disnet, lr/posenet (the scheduler's name "lr" /
# the group's name; model=d has lr/dispnet only). Lightning refuses it without a logger (logger=null,
# fast_dev_run).
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: step
