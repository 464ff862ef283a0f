# Lightning Trainer arguments (typed: undemon.config.TrainerConfig). Steps, not epochs, as in the paper.
accelerator: auto
devices: 1
strategy: auto
num_nodes: 1
precision: 32-true
max_steps: 240000
max_epochs: null
# Validate every N optimizer steps, independent of the epoch length.
val_check_interval: 2000
check_val_every_n_epoch: null
num_sanity_val_steps: 1
log_every_n_steps: 50
# null = true on CPU, "warn" on GPU (grid_sample's CUDA backward has no deterministic kernel).
deterministic: null
default_root_dir: ${paths.output_dir}
