# @package _global_
# Table 3 (§4.5): Overcooked, the enjoyable partner style at constant style weights 0.2, 0.6 and 1.0,
# over the paper's seeds (paper App. E; the paper evaluates "the enjoyable-style agent" there).
#   python -m styleshot.run experiment=table3_style_weight -m [profile=quick hydra/launcher=joblib]
#   python -m styleshot.report        (Table 3's layout beside the paper's rows)
defaults:
  - override /finetune/method: paper   # the paper's form (finetune/method=anchored on the command line: ours)
  - override /env: overcooked
  - override /algo: ppo
  - override /style: enjoyable
  - override /schedule: constant
stage: finetune
hydra:
  sweeper:
    params:
      schedule.w: 0.2,0.6,1.0
      seed: 42,56,73
