# Ours "D+DIS": model=d plus the Deep Image Sampler. DISNet maps (I_l, d_r) -> I''_r and
# (I_r, d_l) -> I''_l. L = L1ap + L2ap + Lds + Llr.
# How DISNet takes the disparity is model.disnet (undemon.config.DisnetConfig): the left view through the
# mirrored images, the disparity scaled by 1/max_disp, the heads adding to the bilinear warp of the
# source (residual: warp, a departure: the paper's heads are the image; docs/results.md §11).
defaults:
  - d

name: d_dis
nets: [dispnet, disnet]
loss:
  terms:
    L2ap:
      _target_: undemon.terms.DISNetAppearance
      weight: 1.0
      detach_disparity: false  # true: L2ap trains DISNet only (the control of docs/results.md §11)
