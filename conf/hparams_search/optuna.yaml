# @package _global_
# Optuna (TPE) search of the learning rate, smoothness weight and initial disparity, minimising the last
# validation's val/abs_rel (train.py returns `optimized_metric`). Needs `pip install -e ".[optuna]"`:
#   python train.py -m hparams_search=optuna                       # 20 trials of the default recipe
#   python train.py -m hparams_search=optuna experiment=smoke hydra.sweeper.n_trials=4
# Every trial gets its own directory <sweep dir>/<its overrides>; Optuna's summary goes to
# <sweep dir>/optimization_results.yaml.
defaults:
  - override /hydra/sweeper: optuna

optimized_metric: val/abs_rel

hydra:
  mode: MULTIRUN
  sweeper:
    _target_: hydra_plugins.hydra_optuna_sweeper.optuna_sweeper.OptunaSweeper
    storage: null          # in memory; e.g. sqlite:///${paths.log_dir}/optuna.db to keep the study
    study_name: undemon
    n_jobs: 1
    direction: minimize
    n_trials: 20
    sampler:
      _target_: optuna.samplers.TPESampler
      seed: 1234
      n_startup_trials: 5   # random trials before TPE models the objective
    params:
      model.optim.lr: tag(log, interval(1e-4, 3e-3))
      model.loss.terms.Lds.weight: interval(0.02, 0.3)
      model.init_disp: choice(0.01, 0.03, 0.05)
