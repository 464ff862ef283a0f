# TensorBoard and CSV together.
tensorboard:
  save_dir: ${paths.output_dir}
  name: tensorboard
  version: ""
csv:
  save_dir: ${paths.output_dir}
  name: csv
  version: ""
