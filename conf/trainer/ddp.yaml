# Multi-GPU / multi-node DDP: `trainer=ddp trainer.devices=4 trainer.num_nodes=2`. data.batch_size is
# per device (effective batch = batch_size x devices x num_nodes); scale model.optim.lr yourself if you
# change the effective batch. Lightning re-launches the script for every local rank with
# hydra.run.dir set to this run's directory, so all ranks share one output directory; files are
# written by rank 0 only.
defaults:
  - default

accelerator: gpu
devices: auto
strategy: ddp
deterministic: warn
