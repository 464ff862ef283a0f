# @package callbacks
# https://lightning.ai/docs/pytorch/stable/api/lightning.pytorch.callbacks.ModelCheckpoint.html
# Keeps <run dir>/checkpoints/last.ckpt (what `resume=` continues from) and the single best checkpoint by
# the validation metric of the dataset's ground truth (undemon.config.VAL_MONITORS: val/abs_rel for depth,
# val/ate_aligned for poses, else val/recon_bis). Checkpoints are
# written when validation ends (the trainer validates every trainer.val_check_interval steps), so the
# monitored metric is always fresh.
model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  # e.g. step_0040000-abs_rel_0.1234.ckpt (undemon.config.checkpoint_filename).
  filename: ${undemon_checkpoint_filename:${data.dataset._target_}}
  auto_insert_metric_name: false
  monitor: ${undemon_val_monitor:${data.dataset._target_}}
  mode: min
  save_top_k: 1
  save_last: true
  # Also save every N optimizer steps (null: only when validation ends). With a value set, the saves
  # between validations still rank by the last logged monitored metric.
  every_n_train_steps: null
  verbose: false
