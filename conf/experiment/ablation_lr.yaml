# @package _global_
# The learning-rate ablation (the rows of Table 4), on the env given on the command line,
# over the paper's seeds (paper App. E).
#   python -m styleshot.run experiment=ablation_lr -m [env=hopper profile=quick hydra/launcher=joblib]
#   python -m styleshot.report        (beside the paper's numbers in experiments/paper_tables.yaml)
# The base policy and the discriminators are built once (pipeline.seed) and shared by every job.
defaults:
  - override /finetune/method: paper   # the paper's form (finetune/method=anchored on the command line: ours)
stage: finetune
hydra:
  sweeper:
    params:
      finetune.lr: 1e-4,5e-5,1e-6
      seed: 42,56,73
