defaults:
  - default

accelerator: cpu
deterministic: true
