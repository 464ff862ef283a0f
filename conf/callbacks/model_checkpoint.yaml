# @package callbacks
# https://lightning.ai/docs/pytorch/stable/api/lightning.pytorch.callbacks.ModelCheckpoint.html
# Keeps <run dir>/checkpoints/last.ckpt (what `resume=` continues from) and the single best checkpoint by
# val/abs_rel. Checkpoints are written when validation ends (the trainer validates every
# trainer.val_check_interval steps), so the monitored metric is always fresh.
model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  # e.g. step_0040000-abs_rel_0.1234.ckpt; the metric is named explicitly because its key has a "/".
  filename: "step_{step:07d}-abs_rel_{val/abs_rel:.4f}"
  auto_insert_metric_name: false
  monitor: val/abs_rel
  mode: min
  save_top_k: 1
  save_last: true
  # Also save every N optimizer steps (null: only when validation ends). With a value set, the saves
  # between validations still rank by the last logged val/abs_rel.
  every_n_train_steps: null
  verbose: false
