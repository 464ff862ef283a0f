# @package _global_
# The recipe of data=stereo_folder (picked with that group): self-supervised on your own rectified
# pairs. Measured on a real pair in docs/results.md.
#
# Stereo pairs only (num_frames 1; conf/data/stereo_folder.yaml picks model d_dis = DispNet + DISNet):
# that suits any folder, one pair or many, a sequence or not. For a video sequence (frames sorted by
# name) add the temporal term with `model=d_dis_p data.num_frames=3`.
data:
  height: 320
  width: 384
  num_frames: 1
  batch_size: 1
  num_workers: 0
  augment:
    enabled: false

model:
  init_disp: 0.05
  loss:
    terms:
      L1ap: {mask_out_of_view: true}
  optim:
    lr: 1.0e-3
    fused: true

trainer:
  precision: ${undemon_cpu_precision:}
  max_steps: 2000
  val_check_interval: 500
  log_every_n_steps: 50
  num_sanity_val_steps: 0
