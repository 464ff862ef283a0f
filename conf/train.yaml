# Primary config of `python train.py` (see README "Training").
#
# `train_schema` (undemon.config.TrainConfig, a dataclass in Hydra's ConfigStore) comes first, so every
# group option below is merged into a typed node: a misspelt key or a wrongly typed value fails at
# composition. The top-level keys (seed, resume, ckpt_path, init_from, tags, test, test_ckpt, baseline,
# num_threads, ...) keep the schema's defaults, documented there; the groups below state what differs.
#
#   python train.py                          # default synthetic recipe (experiment=synthetic), model d_dis_p
#   python train.py model=d                  # the "D" ablation (DispNet only)
#   python train.py experiment=smoke         # ~1 minute on the tiny synthetic world
#   python train.py experiment=paper_kitti   # the paper's recipe on KITTI (GPU)
#   python train.py -m hparams_search=ablation   # model={d,d_dis,d_dis_p} x seed={0,...,4}
#   python train.py resume=logs/train/runs/<date>   # continue that run in its own directory
#   python train.py init_from=CKPT           # a new run starting from a checkpoint's weights (fine-tuning)
#   python train.py debug=fast_dev_run       # debug=default|fast_dev_run|limit|overfit|profiler
#   python train.py logger=wandb             # logger=tensorboard|csv|many|wandb|mlflow
defaults:
  - train_schema
  - _self_
  - model: d_dis_p
  - data: synthetic
  - trainer: default
  - logger: tensorboard
  - callbacks: default
  - paths: default
  - hydra: default
  # The recipe of the chosen data, conf/experiment/<data>.yaml, where there is one (the synthetic
  # world's, the stereo folder's, KITTI's); data without one trains with the schema's defaults. An
  # experiment named on the command line wins.
  - optional experiment: ${data}
  # Sweeps (`hparams_search=ablation`, `hparams_search=optuna`), off by default.
  - hparams_search: null
  # Debugging runs (`debug=fast_dev_run`, `limit`, `overfit`, `profiler`, `default`), off by default.
  - debug: null
  # Machine-specific, git-ignored overrides (e.g. a SLURM launcher), if conf/local/default.yaml exists.
  - optional local: default

