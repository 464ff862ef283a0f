# KITTI odometry (sequences/XX, poses/XX.txt); val/test = sequence 09 snippets (shipped list). Training
# needs `data.train_split=<list of sequences 00-08 frames>`, since no such list is shipped.
root: ${paths.data_dir}/kitti_odometry
mode: odometry
train_split: null
val_split: pkg://odometry/test_files_09.txt
test_split: pkg://odometry/test_files_09.txt
height: 256
width: 512
num_frames: 3
image_ext: auto
batch_size: 4
num_workers: 4
synthetic: null
