# @package _global_
# One GPU, set up for speed (`bash benchmarks/gpu.sh` measures it and projects the paper's 240K steps);
# none of these changes the maths.
defaults:
  - default@trainer

trainer:
  accelerator: gpu
  # bf16 autocast for the nets, losses in fp32 (GPUs before Ampere have no bf16: use 16-mixed).
  precision: bf16-mixed
  # cuDNN times its kernels once for the fixed input size and keeps the fastest.
  benchmark: true
  # grid_sample's CUDA backward has no deterministic kernel, so GPU runs are not bit-exact anyway;
  # deterministic mode would only restrict cuDNN to slower kernels (trainer.deterministic=warn for it).
  deterministic: false

model:
  speed:
    channels_last: true
    compile_nets: true
    compile_losses: true

data:
  pin_memory: true
  # One loader worker per core but one: KITTI-size PNG decoding must keep up with the GPU's steps.
  num_workers: ${undemon_num_workers:}
