# A dataset of the researcher's own code (tests/extending/shifted_texture.py): this YAML is found through
# `hydra.searchpath=[file://tests/extending/conf]`, the class with tests/ on PYTHONPATH.
dataset:
  _target_: extending.shifted_texture.ShiftedTextureDataset
  disparity_px: 4
root: ${paths.data_dir}/shifted_texture
train_split: train.txt
val_split: val.txt
test_split: test.txt
