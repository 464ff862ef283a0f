# Ours "D": DispNet only, bilinear-sampler (BIS) reconstruction of both views.
# L = L1ap + Lds + Llr, every term summed over model.loss.num_scales (4) scales. A term's key is its
# TensorBoard tag (train/<key>), `weight` its λ, the other keys its arguments (undemon.terms).
name: d
nets: [dispnet]
loss:
  terms:
    L1ap:
      _target_: undemon.terms.BilinearStereoAppearance
      weight: 1.0
      mask_out_of_view: false  # the paper averages every pixel
    Lds:
      _target_: undemon.terms.EdgeAwareSmoothness
      weight: 0.1  # λ_ds: scale s gets 0.1 / 2^s
    Llr:
      _target_: undemon.terms.LeftRightConsistency
      weight: 1.0
      padding_mode: border  # a consistent pair costs 0 also where it leaves the other view
