# @package callbacks
# Off by default (an extra forward every log_every_n_steps): the RMS and cosine of L1ap's and L2ap's
# gradients on DispNet's finest disparity (grad/*), for models with DISNet. Add it to the default list:
#   python train.py model=d_dis 'callbacks=[default,disparity_gradients]'
disparity_gradients:
  _target_: undemon.probe.DisparityGradients
  terms: [L1ap, L2ap]
