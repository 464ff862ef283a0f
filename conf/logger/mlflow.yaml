# https://lightning.ai/docs/pytorch/stable/api/lightning.pytorch.loggers.mlflow.html
# MLflow into local files (no server): every run of the project goes to ${paths.log_dir}/mlflow as one
# experiment per task; browse with `mlflow ui --backend-store-uri file:<log dir>/mlflow`. Set
# logger.mlflow.tracking_uri=http://host:5000 for a tracking server. Needs `pip install -e ".[mlflow]"`.
mlflow:
  _target_: lightning.pytorch.loggers.mlflow.MLFlowLogger
  experiment_name: ${task_name}
  run_name: null      # MLflow picks a name; the run directory is in the logged params (overrides)
  tracking_uri: file:${paths.log_dir}/mlflow
  tags: null
  save_dir: null
  log_model: false
  prefix: ""
  artifact_location: null
