# UnDEMoN 2.0 ("D+DIS+P"): DispNet + DISNet + PoseNet. PoseNet adds the temporal reconstruction L3ap
# (I_t from its temporal neighbours with metric depth from d_l, the predicted pose and K); needs
# data.num_frames >= 2. L = L1ap + L2ap + L3ap + Lds + Llr; loss weights and optimizer: the schema's
# defaults (undemon.config.ModelConfig), the same for the three ablations.
name: d_dis_p
nets: [dispnet, disnet, posenet]
