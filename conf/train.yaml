# Primary config of `python train.py` (see README "Training").
#
# `train_schema` (undemon.config.TrainConfig, a dataclass in Hydra's ConfigStore) comes first, so every
# group option below is merged into a typed node: a misspelt key or a wrongly typed value fails at
# composition. `_self_` comes before the groups, so the group options override the values here.
#
#   python train.py                          # default synthetic recipe (experiment=synthetic), model d_dis_p
#   python train.py model=d                  # the "D" ablation (DispNet only)
#   python train.py experiment=smoke         # ~1 minute on the tiny synthetic world
#   python train.py experiment=paper_kitti   # the paper's recipe on KITTI (GPU)
#   python train.py -m hparams_search=ablation   # model={d,d_dis,d_dis_p} x seed={0,1,2}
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

task_name: train
# seed_everything(seed, workers=True); the ablation sweep uses 0, 1, 2.
seed: 0
# null, or the directory of an earlier run to continue (same directory, from checkpoints/last.ckpt,
# with that run's overrides).
resume: null
# lightning-hydra-template's spelling of resume: a run directory or its checkpoints/last.ckpt.
ckpt_path: null
# null, or a checkpoint whose weights start a new run (nets in both are loaded, the others start fresh).
init_from: null
# Labels of the run (metrics.json, the loggers, the log).
tags: [dev]
# Print the composed config as a tree at start (also saved as config_tree.txt in the run directory).
print_config: true
# What train.py returns to a Hydra sweeper (Optuna): val/<metric> or test/<metric>.
optimized_metric: ${undemon_val_monitor:${data.dataset._target_}}
# Test the trained model (and write metrics.json) after fitting.
test: true
# Weights to test: best (the checkpoint callback's monitor, e.g. val/abs_rel) or last.
test_ckpt: best
# Add the "train set mean" baseline row (per-pixel mean of the training ground truth) to the table.
baseline: true
# torch.set_num_threads for training (null = one per core).
num_threads: null
