# PPO (Schulman et al. 2017) with the usual MuJoCo settings: 64x64 tanh MLPs, 2048 frames a batch,
# 10 epochs of minibatch 64, Adam 3e-4, clip 0.2, GAE(0.99, 0.95). Budgets come from the profile.
defaults:
  - /schema/algo/ppo@_here_
  - _self_

name: ppo
total_frames: ${profile.budget.ppo.total_frames}
frames_per_batch: ${profile.budget.ppo.frames_per_batch}
epochs: 10
minibatch_size: 64
gamma: 0.99
hidden_sizes: [64, 64]
activation: tanh        # relu: a SAC actor's layers (finetune.algo=ppo on the SAC base sets it)
max_grad_norm: 0.5
anneal_lr: true
critic_warmup_frames: 0   # the batches of the first this many frames train the critic alone

loss:
  _target_: torchrl.objectives.ClipPPOLoss
  _partial_: true
  clip_epsilon: 0.2
  entropy_coeff: 0.0
  critic_coeff: 0.5
  loss_critic_type: l2
  normalize_advantage: true
value_estimator:
  _target_: torchrl.objectives.value.GAE
  _partial_: true
  gamma: ${algo.gamma}
  lmbda: 0.95
  average_gae: false
optim:
  _target_: torch.optim.Adam
  _partial_: true
  lr: 3.0e-4
  eps: 1.0e-5
collector:
  _target_: torchrl.collectors.Collector
  _partial_: true
  frames_per_batch: ${algo.frames_per_batch}
  total_frames: ${algo.total_frames}
  auto_register_policy_transforms: false
