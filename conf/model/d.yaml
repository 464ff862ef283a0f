# Ours "D": DispNet only, bilinear-sampler (BIS) reconstruction of both views.
# L = L1ap + Lds + Llr (all terms at 4 scales; see undemon.config.ModelConfig for every key).
name: d
nets: [dispnet]
