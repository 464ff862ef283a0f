# UnDEMoN 2.0 ("D+DIS+P"): DispNet + DISNet + PoseNet. PoseNet adds the temporal reconstruction L3ap
# (I_t from I_{t-1}, I_{t+1} with metric depth from d_l, the predicted pose and K); needs data.num_frames >= 2.
# L = L1ap + L2ap + L3ap + Lds + Llr. Loss weights and optimizer are the paper's (schema defaults):
name: d_dis_p
nets: [dispnet, disnet, posenet]
max_disp: 0.3
init_disp: null
pose_scale: 0.1
nonfinite_patience: 5
loss:
  num_scales: 4
  lambda_ap1: 1.0
  lambda_ap2: 1.0
  lambda_ap3: 1.0
  lambda_ds: 0.1   # scale s gets 0.1 / 2^s
  lambda_lr: 1.0
  alpha: 0.85
  charb_alpha: 0.45
  charb_eps: 0.001
optim:
  lr: 1.0e-4
  betas: [0.9, 0.99]
  milestones: [0.6, 0.8]   # lr halved at 3/5 and again at 4/5 of the total steps
  gamma: 0.5
  lr_mult: {dispnet: 1.0, disnet: 1.0, posenet: 1.0}
  fused: null             # Adam(fused=...): one kernel per update; null = PyTorch default
metrics:
  crop: garg
  min_depth: 0.001
  max_depth: 80.0
  median_scaling: false
  post_process: false     # monodepth flip post-processing for val/test (as eval.post_process)
speed:                     # same maths, faster (benchmarks/README.md): NHWC nets, torch.compile
  channels_last: false
  compile_nets: false
  compile_losses: false
  compile_mode: null
