defaults:
  - default

accelerator: gpu
devices: 1
# grid_sample's CUDA backward (both samplers) has no deterministic kernel: warn instead of failing.
deterministic: warn
