# TensorBoard event files in <run dir>/tensorboard (a resumed run appends to the same directory).
tensorboard:
  save_dir: ${paths.output_dir}
  name: tensorboard
  version: ""
