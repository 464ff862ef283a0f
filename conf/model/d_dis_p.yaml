# UnDEMoN 2.0 ("D+DIS+P"): model=d_dis plus PoseNet. PoseNet adds the temporal reconstruction L3ap (I_t
# from its temporal neighbours with metric depth from d_l, the predicted pose and K); needs
# data.num_frames >= 2. L = L1ap + L2ap + L3ap + Lds + Llr.
defaults:
  - d_dis

name: d_dis_p
nets: [dispnet, disnet, posenet]
loss:
  terms:
    L3ap:
      _target_: undemon.terms.TemporalAppearance
      weight: 1.0
      form: paper  # I_{t+1} only, every pixel (all_sources_masked: t-1 and t+1, in-view pixels)
