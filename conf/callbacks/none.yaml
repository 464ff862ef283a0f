# @package callbacks
# No callbacks at all (`callbacks=none`), e.g. for fast_dev_run, which drops the loggers that
# lr_monitor needs. train.py still adds a progress bar when trainer.enable_progress_bar is true.
