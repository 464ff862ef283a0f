# python predict.py ckpt_path=CKPT input=PATH [output=DIR] [key=value ...]
# Runs undemon.predict.run; see that module's docstring for the inputs, outputs and the focal default.
# `predict_schema` (undemon.config.PredictConfig) comes first: a misspelt key fails at composition.
defaults:
  - predict_schema
  - _self_

ckpt_path: ???          # a checkpoint written by train.py (any ablation: d, d_dis, d_dis_p)
input: ???              # an image, a folder of png/jpg/jpeg images, a multi-frame gif/tiff, or a video
# folder for <stem>_disp.png, <stem>_depth.png (and .npy with save_npy); a new one per run by default
output: predictions/${now:%Y-%m-%d_%H-%M-%S}
batch_size: 4
post_process: false     # monodepth flip post-processing (doubles the compute)
save_npy: false         # also write float32 disparity (fraction of width) and depth (m) at the input size
focal: null             # px at the input size; null: calib, else the training fx scaled to the input width
calib: null             # KITTI calib_cam_to_cam.txt: P_rect_02[0,0] rescaled by W_input / S_rect_02 width
baseline: null          # metres; null: the checkpoint's training baseline (what the network learned)
device: auto            # auto | cpu | cuda
backend: auto           # auto (the fastest measured on the device) | eager | jit | compile | onnxruntime
precision: 32-true      # 32-true | bf16-mixed (bf16 convolutions: faster on CPUs with AMX, ~1e-3 off)
progress: true
save_ply: false         # also <stem>.ply: coloured point cloud in metres (camera frame: x right, y down, z forward)
ply_max_depth: 80.0     # metres; farther pixels (and the sky) are left out of the point cloud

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
