# @package _global_
# Fig. 6 (§4.4): unseen random style vectors (style=random, by index and pipeline seed), each fine-tuned and set
# against the multi-task policy graded zero-shot on it. The quick count is 20 vectors (about 2 h two at a time on
# 2 cores); the paper's is 200:
#   python -m styleshot.run experiment=fig6_unseen -m [profile=quick hydra/launcher=joblib]
#   python -m styleshot.run experiment=fig6_unseen profile=paper -m "style.index=range(0,200)"
#   python -m styleshot.report        (per vector, the mean cos and MSE of each with t-intervals, the fine-tune's
#                                      share of wins, and the scatter of fine-tune against multi-task cos)
# The multi-task policy is built once per pipeline (by content key) and graded once per vector.
defaults:
  - override /finetune/method: paper   # the paper's form (finetune/method=anchored on the command line: ours)
  - override /style: random
  - override /baseline: multitask
stage: finetune
hydra:
  sweeper:
    params:
      stage: finetune,baseline
      style.index: range(0,20)
      seed: 42
