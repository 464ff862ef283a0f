# @package _global_
# The paper's ablation (Table 1 rows D, D+DIS, D+DIS+P), 3 seeds each:
#   python train.py -m hparams_search=ablation   (add e.g. experiment=smoke for a quick try)
# Every job gets its own directory <sweep dir>/<job number> with its own metrics.json; collect them with
#   undemon-table <sweep dir>
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      model: d,d_dis,d_dis_p
      seed: 0,1,2
