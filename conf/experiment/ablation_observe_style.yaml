# @package _global_
# Does the policy do better when it sees the style so far? reward.observe_style off and on (the running
# ẑ appended to the actor's and critic's observation, its weights starting at zero), over the paper's seeds.
#   python -m styleshot.run experiment=ablation_observe_style -m [style=mix_0011 profile=quick hydra/launcher=joblib]
#   python -m styleshot.report        (the gain over Original RL of each setting)
# The base policy and the discriminators are built once (pipeline.seed) and shared by every job.
defaults:
  - override /finetune/method: paper   # the paper's form (finetune/method=anchored on the command line: ours)
stage: finetune
hydra:
  sweeper:
    params:
      reward.observe_style: false,true
      seed: 42,56,73
