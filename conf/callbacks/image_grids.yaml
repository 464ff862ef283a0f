# @package callbacks
# Paper Figures 4 and 6: on the first validation batch (the same scenes every time), grids with one column
# per sample and the rows target | BIS reconstruction | DISNet reconstruction | disparity |
# |target - BIS| | |target - DIS| for both views (DISNet rows only when the model has one), plus
# target | reconstruction | error for the temporal (PoseNet) view. TensorBoard tags <tag_prefix>/left,
# /right, /temporal and a /legend text. A run without validation (a stereo folder without val_split)
# gets the same grids of a fixed training batch (its first samples, not augmented) under
# <train_tag_prefix>/. Does nothing without a TensorBoard logger.
image_grids:
  _target_: undemon.callbacks.ImageGrids
  # Log after every N-th validation (counted per validation run, the sanity check excluded).
  every_n_epochs: 1
  # Samples (columns) per grid.
  max_images: 4
  tag_prefix: val_images
  # Colour maps (undemon.viz.CMAPS: magma, turbo).
  disp_cmap: magma
  error_cmap: turbo
  # Without validation: log every N optimizer steps and at the end (null: at trainer.val_check_interval).
  train_every_n_steps: null
  train_tag_prefix: train_images
