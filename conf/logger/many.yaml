# TensorBoard and CSV together (`logger=many`). Another combination: a file like this one (in conf/logger/
# or the git-ignored conf/local/) whose defaults list the loggers you want, e.g. tensorboard + wandb.
defaults:
  - tensorboard
  - csv
