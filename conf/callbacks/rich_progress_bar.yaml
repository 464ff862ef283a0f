# @package callbacks
# https://lightning.ai/docs/pytorch/stable/api/lightning.pytorch.callbacks.RichProgressBar.html
rich_progress_bar:
  _target_: lightning.pytorch.callbacks.RichProgressBar
