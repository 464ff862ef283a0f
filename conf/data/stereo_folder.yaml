# Your own rectified stereo rig (undemon.data.stereo_folder): <root>/left/, right/ (same file names),
# calib.yaml (focal px, baseline m) and, optionally, disp/ (ground-truth disparity for eval.py
# eval=stereo_folder). `python train.py data=stereo_folder data.root=DIR`; the recipe (size, steps,
# lr) is conf/experiment/stereo_folder.yaml, picked with this group.
#
# Stereo pairs only (num_frames 1, model d_dis = DispNet + DISNet): that suits any folder, one pair or
# many, a sequence or not. For a video sequence (frames sorted by name) add the temporal term with
# `model=d_dis_p data.num_frames=3`.
defaults:
  - override /model@_global_.model: d_dis

root: ${paths.data_dir}/stereo_folder
mode: stereo_folder
# Split lists (one left file name per line, relative to root); null: train on every pair, no val/test.
train_split: null
val_split: null
test_split: null
num_frames: 1
image_ext: auto
batch_size: 1
num_workers: 0
synthetic: null
