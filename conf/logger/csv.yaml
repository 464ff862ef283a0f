# https://lightning.ai/docs/pytorch/stable/api/lightning.pytorch.loggers.csv_logs.html
# metrics.csv in <run dir>/csv.
csv:
  _target_: lightning.pytorch.loggers.CSVLogger
  save_dir: ${paths.output_dir}
  name: csv
  version: ""
  prefix: ""
  flush_logs_every_n_steps: 100
