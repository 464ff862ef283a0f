# python predict.py ckpt_path=CKPT input=PATH [output=DIR] [key=value ...]
# Runs undemon.predict.run; see that module's docstring for the inputs, outputs and the focal default.
# `predict_schema` (undemon.config.PredictConfig, every key documented there) comes first: a misspelt
# key fails at composition.
defaults:
  - predict_schema
  - _self_

# The CLI's default output folder: a new one per run (the other keys keep the schema's defaults).
output: predictions/${now:%Y-%m-%d_%H-%M-%S}

hydra:
  job:
    chdir: false
  # Keep the composed config and the log beside the predictions they produced.
  run:
    dir: ${output}
  output_subdir: .hydra
  help:
    # predict.py has no config groups (the conf/ folder is shared with train.py): every option is a key.
    template: |
      python predict.py ckpt_path=CKPT input=PATH [output=DIR] [key=value ...]: disparity and metric depth
      (and point clouds with save_ply=true) for your own images, folders or videos.

      == Configuration groups ==
      ${undemon_config_groups:}
      == Config ==
      Override anything in the config (foo.bar=value)

      $CONFIG
      ${hydra.help.footer}
