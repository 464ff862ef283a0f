# The synthetic KITTI-like world (undemon.synth), its KITTI raw tree (<root>/raw) read by
# undemon.data.datasets.KittiRawDataset. prepare_data() generates the world under `root` when it is
# missing; the experiment picks the preset, the sizes and the dataset's options (gt_source, cache_mb).
# Null splits: the world's own lists (<root>/raw/splits/{train,val,test}_files.txt).
dataset:
  _target_: undemon.data.datasets.KittiRawDataset
root: ${paths.data_dir}/synthetic/${data.synthetic.preset}
synthetic:
  preset: default
  seed: 0
