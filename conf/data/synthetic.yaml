# The synthetic KITTI-like world (undemon.synth), in the KITTI raw layout. prepare_data()
# generates it under `root` when it is missing; the experiment picks the preset and the sizes.
root: ${paths.data_dir}/synthetic/${data.synthetic.preset}
mode: raw
train_split: null   # root/raw/splits/{train,val,test}_files.txt
val_split: null
test_split: null
height: 64
width: 128
num_frames: 3
gt_source: lidar_x
batch_size: 8
num_workers: 2
synthetic:
  preset: default
  seed: 0
