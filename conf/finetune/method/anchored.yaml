# The target's own pairs in SAC's actor loss (styleshot.algos.anchor; ROT, Haldar et al. 2022; TD3+BC, Fujimoto
# & Gu 2021): Q-filtered -log pi(a_target | s), the RL term at q_scale / mean|Q|, the BC weight under a return floor.
# The pairs: the demo (style=demo), the named style's expert episodes (the dataset's train split), or for a mix or
# a vector every expert's, drawn in proportion to the target's entries.
defaults:
  - /schema/finetune/method/anchored@_here_
  - _self_

name: anchored
bc_weight: 1.0
q_scale: 2.5
q_filter: true
batch_size: 256
task_floor: 0.9
floor_lr: 1.0
floor_max: 10.0
floor_episodes: 5
keep_best: true       # keep the best periodic weights (every profile.eval_every_frames) that keep task_floor x the base's return
