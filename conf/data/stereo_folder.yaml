# Your own rectified stereo rig (undemon.data.stereo_folder): <root>/left/, right/ (same file names),
# calib.yaml (focal px, baseline m) and, optionally, disp/ (ground-truth disparity for eval.py
# eval=stereo_folder). `python train.py data=stereo_folder data.root=DIR`; the recipe (model, size,
# snippets, steps, lr) is conf/experiment/stereo_folder.yaml, picked with this group.
#
# The model suits any folder (d_dis: DispNet + DISNet, stereo pairs only; a model=... on the command line
# wins). The recipe's experiment cannot override a group (it is picked by interpolation), so it is here.
defaults:
  - override /model@_global_.model: d_dis

# Split lists (one left file name per line, relative to root); null: train on every pair, no val/test.
dataset:
  _target_: undemon.data.stereo_folder.StereoFolderDataset
root: ${paths.data_dir}/stereo_folder
