# @package _global_
# Table 5 (App. F.2): the four single styles, fine-tuned from the base policy, over the paper's seeds (paper App. E).
#   python -m styleshot.run experiment=table5_single_styles -m [env=hopper profile=quick hydra/launcher=joblib]
#   python -m styleshot.report        (beside the paper's numbers in experiments/paper_tables.yaml)
# The base policy and the discriminators are built once (pipeline.seed) and shared by every job.
defaults:
  - override /finetune/method: paper   # the paper's form (finetune/method=anchored on the command line: ours)
stage: finetune
hydra:
  sweeper:
    params:
      style: smooth,energy,posture,speed
      seed: 42,56,73
