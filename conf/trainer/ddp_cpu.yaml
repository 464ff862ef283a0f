# DDP with 2 CPU processes (gloo backend), for tests and CPU-only machines. ddp_spawn starts the
# workers from inside the process (works under pytest and in-process runs); `trainer.strategy=ddp`
# re-launches the script instead.
defaults:
  - default

accelerator: cpu
devices: 2
strategy: ddp_spawn
deterministic: true
