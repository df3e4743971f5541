# @package _global_
# Table 4 (§4.5): Overcooked, the fine-tune's learning rate 1e-4, 5e-5 and 1e-6 (the enjoyable
# partner style, as in Table 3; the paper does not name Table 4's style), over the paper's seeds.
#   python -m styleshot.run experiment=table4_lr -m [profile=quick hydra/launcher=joblib]
#   python -m styleshot.report        (Table 4's layout beside the paper's rows)
defaults:
  - override /finetune/method: paper   # the paper's form (finetune/method=anchored on the command line: ours)
  - override /env: overcooked
  - override /algo: ppo
  - override /style: enjoyable
stage: finetune
hydra:
  sweeper:
    params:
      finetune.lr: 1e-4,5e-5,1e-6
      seed: 42,56,73
