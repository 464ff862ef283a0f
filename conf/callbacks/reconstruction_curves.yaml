# @package callbacks
# The appearance loss of the bilinear sampler (BIS) and of DISNet in ONE TensorBoard chart ("Custom
# Scalars" tab), one chart for training and one for validation. The model logs the scalars; this only
# registers the chart layout. Does nothing without a TensorBoard logger. (The paper's Fig. 5 compares
# runs: docs/figures/ablation_figures.py.)
reconstruction_curves:
  _target_: undemon.callbacks.ReconstructionCurves
  category: reconstruction loss (BIS vs DIS)
  # chart title -> scalar tags drawn as its lines
  charts:
    train: [train/recon_bis, train/recon_dis]
    val: [val/recon_bis, val/recon_dis]
