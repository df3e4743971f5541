# @package _global_
# The steering-reward diagnostic (issue 17, item 2): does SAC climb the style reward on Hopper, and
# does it when the reward is alone? mix_0011 fine-tunes over the style weight alpha, the env reward's
# weight (0: the style reward alone) and the fine-tune lr; `styleshot.report` renders the table
# "Does the style reward climb?" (train/style_reward, first fifth -> last fifth, beside return and cos).
#   python -m styleshot.run --config-dir experiments/probes/conf experiment=diag_style_reward -m [profile=quick hydra/launcher=joblib hydra.launcher.n_jobs=2 threads=1]
#   python -m styleshot.report
defaults:
  - override /finetune/method: paper   # the paper's reward under study (each lever names its own too)
stage: finetune
hydra:
  sweeper:
    params:
      reward.alpha: 0.4,8
      reward.env_weight: 1,0
      finetune.lr: 1e-4,3e-4
      seed: 42
