# @package _global_
# Fig. 7 (§4.4): the task reward of two fine-tuned interpolated style vectors (paper: 3,237 and 3,222), over the
# paper's seeds; the report's fine-tune table gives each vector's return beside the base's and its cos.
#   python -m styleshot.run experiment=fig7_interpolation -m [env=hopper profile=quick hydra/launcher=joblib]
#   python -m styleshot.report
defaults:
  - override /finetune/method: paper   # the paper's form (finetune/method=anchored on the command line: ours)
  - override /style: vector
stage: finetune
hydra:
  sweeper:
    params:
      style.vector: "[0.2,0.3,0.8,0.3],[0.2,0.4,0.5,0.6]"
      seed: 42,56,73
