# A dataset of the researcher's own code (tests/extending/shifted_texture.py): found by
# `hydra.searchpath=[file://tests/extending/conf]`, its class importable with tests/extending on PYTHONPATH.
dataset:
  _target_: shifted_texture.ShiftedTextureDataset
  disparity_px: 4
root: ${paths.data_dir}/shifted_texture
train_split: train.txt
val_split: val.txt
test_split: test.txt
