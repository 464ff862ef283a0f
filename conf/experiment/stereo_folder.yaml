# @package _global_
# The recipe of data=stereo_folder (picked with that group): self-supervised on your own rectified
# pairs, sized for about 8 minutes on a 2-core CPU whatever the number of pairs (steps, not epochs).
# Measured on real pairs in docs/results.md §8.6.
#
# Stereo pairs only (num_frames 1; conf/data/stereo_folder.yaml picks model d_dis = DispNet + DISNet):
# that suits any folder, one pair or many, a sequence or not. For a video sequence (frames sorted by
# name) add the temporal term with `model=d_dis_p data.num_frames=3`.
data:
  height: 256      # 256x320 instead of 320x384, 600 steps instead of 2000: 8 min on 2 cores
  width: 320
  num_frames: 1
  batch_size: 1
  num_workers: 0
  augment:
    enabled: false

model:
  init_disp: 0.05
  disnet: {residual: none}  # the paper's heads: the warp residual took Motorcycle's EPE 3.5 -> 11.4 px (§11.9)
  loss:
    terms:
      L1ap: {mask_out_of_view: true}
  optim:
    lr: 1.0e-3
    fused: true

trainer:
  max_steps: 600
  val_check_interval: 300
  log_every_n_steps: 50
  num_sanity_val_steps: 0
