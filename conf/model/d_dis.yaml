# Ours "D+DIS": model=d plus the Deep Image Sampler. DISNet maps (I_l, d_r) -> I''_r and
# (I_r, d_l) -> I''_l. L = L1ap + L2ap + Lds + Llr.
defaults:
  - d

name: d_dis
nets: [dispnet, disnet]
loss:
  terms:
    L2ap:
      _target_: undemon.terms.DISNetAppearance
      weight: 1.0
