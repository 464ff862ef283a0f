# Ours "D+DIS": DispNet + the Deep Image Sampler. DISNet maps (I_l, d_r) -> I''_r and (I_r, d_l) -> I''_l.
# L = L1ap + L2ap + Lds + Llr.
name: d_dis
nets: [dispnet, disnet]
