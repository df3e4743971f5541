# A style reward from a discriminator trained online between the target's windows and the policy's (styleshot.reward.amp;
# AMP, Peng et al. 2021; DAC, Kostrikov et al. 2019): LSGAN on the window features with a gradient penalty and a
# replay of past policy windows, alpha x max(0, 1 - (D - 1)^2 / 4) recomputed on every SAC minibatch, the env reward
# scaled by its running mean |r|, the style weight under a return floor. The target's windows: the demo's, or the
# experts' train-split episodes (a mix or a vector: in proportion to its entries).
defaults:
  - /schema/finetune/method/adversarial@_here_
  - _self_

name: adversarial
alpha: 1.0
hidden_sizes: [256, 256]
lr: 1.0e-4
updates_per_batch: 2
batch_size: 256
grad_penalty: 10.0
replay_windows: 20000
warmup_updates: 500
task_floor: 0.9
floor_lr: 1.0
floor_max: 10.0
floor_episodes: 5
keep_best: true       # keep the best periodic weights (every profile.eval_every_frames) that keep task_floor x the base's return
