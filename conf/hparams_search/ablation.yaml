# @package _global_
# The paper's ablation (Table 1 rows D, D+DIS, D+DIS+P), 5 seeds each (the paired intervals of
# undemon-table need them to resolve a gap of the paper's size, docs/results.md §11):
#   python train.py -m hparams_search=ablation   (add e.g. experiment=smoke for a quick try;
#   hydra.sweeper.params.seed=0,1,2 for fewer seeds)
# Every job gets its own directory <sweep dir>/<job number> with its own metrics.json; collect them with
#   undemon-table <sweep dir>
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      model: d,d_dis,d_dis_p
      seed: 0,1,2,3,4
