# @package callbacks
# Paper Figure 5: the appearance loss of the bilinear sampler (BIS), of DISNet and of their combination in
# ONE TensorBoard chart ("Custom Scalars" tab), one chart for training and one for validation. The model
# logs the scalars; this only registers the chart layout. Does nothing without a TensorBoard logger.
reconstruction_curves:
  _target_: undemon.callbacks.ReconstructionCurves
  category: reconstruction loss (BIS vs DIS vs combined)
  # chart title -> scalar tags drawn as its lines
  charts:
    train: [train/recon_bis, train/recon_dis, train/recon_combined]
    val: [val/recon_bis, val/recon_dis, val/recon_combined]
