# @package _global_
# The recipe of data=stereo_folder (picked with that group): self-supervised on your own rectified
# pairs. Measured on a real pair in docs/results.md.
data:
  height: 320
  width: 384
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
