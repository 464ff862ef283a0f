# @package callbacks
# The callbacks of a training run (lightning-hydra-template style): each file of this group puts one
# callback under its own key of `callbacks`, and train.py instantiates every entry that has a
# `_target_`. Turn one off with `callbacks.image_grids=null`, all of them with `callbacks=none`,
# change one with e.g. `callbacks.image_grids.every_n_epochs=5`.
#
# What a run gets:
#   model_checkpoint      checkpoints/last.ckpt + the best one by val/abs_rel
#   progress_bar          a bar over the run's steps with its ETA (plain lines when not on a terminal)
#   lr_monitor            the learning rate of every parameter group (lr/dispnet, lr/disnet, lr/posenet)
#   reconstruction_curves one TensorBoard chart of the BIS / DISNet reconstruction loss
#   image_grids           targets, BIS and DISNet reconstructions, disparity, error maps (Figs. 4 and 6)
#   metric_table          depth metrics per validation: TensorBoard text + metrics_table.csv/.md
#   trajectory_plot       odometry data: the chained validation trajectory vs the ground truth
#   run_clock             CPU and wall seconds of the fit at every validation (time/*)
defaults:
  - model_checkpoint
  - progress_bar
  - lr_monitor
  - reconstruction_curves
  - image_grids
  - metric_table
  - trajectory_plot
  - run_clock
  - _self_
