# SAC (Haarnoja et al. 2018) with CleanRL's Hopper settings: 256x256 MLPs, batch 256, Adam at 3e-4 for
# the actor and 1e-3 for the critics and the temperature, tau 0.005, gamma 0.99, automatic entropy
# tuning (target entropy -|A|), one update per frame. Tianshou's form (both at 1e-3, a fixed
# alpha = 0.2) is `algo.optim.actor_lr=1e-3 algo.loss.fixed_alpha=true algo.loss.alpha_init=0.2`: on
# Hopper at 100k it learnt slower here (experiments/RESULTS.md). Budgets come from the profile.
defaults:
  - /schema/algo/sac@_here_
  - _self_

name: sac
total_frames: ${profile.budget.sac.total_frames}
frames_per_batch: ${profile.budget.sac.frames_per_batch}
init_random_frames: ${profile.budget.sac.init_random_frames}
utd_ratio: 1.0          # gradient updates per collected frame
gamma: 0.99
n_steps: 1              # the critic's TD target: 1 is TD(0), n sums the next n rewards (gamma^k bootstrap)
hidden_sizes: [256, 256]
critic_layer_norm: false  # true: Linear -> LayerNorm -> ReLU in each hidden layer of the Q critics
batch_size: 256
buffer_size: 1000000
max_grad_norm: null
learning_starts: 0        # frames the current policy collects (after init_random_frames) before the first update
critic_warmup_frames: 0   # then this many frames' updates train the critics only (the actor and alpha wait)
candidates: ${oc.select:profile.budget.sac.candidates,1}   # the base: the best of this many seeds' builds on fresh episodes (the profile's budget)
keep_best: true           # the base keeps its best periodic evaluation's weights, re-evaluated on fresh episodes

loss:
  _target_: torchrl.objectives.SACLoss
  _partial_: true         # actor, critic and action spec are built at run time
  num_qvalue_nets: 2
  loss_function: l2
  alpha_init: 1.0
  fixed_alpha: false      # true: alpha stays alpha_init (log alpha a buffer, no optimiser group)
  target_entropy: auto
  delay_actor: false
  delay_qvalue: true
target_update:
  _target_: torchrl.objectives.SoftUpdate
  _partial_: true
  tau: 0.005
optim:                    # one optimiser, a parameter group per network (algos.sac.make_sac_optimizer)
  _target_: styleshot.algos.sac.make_sac_optimizer
  _partial_: true         # the loss comes at run time
  optimizer:
    _target_: torch.optim.Adam
    _partial_: true
    fused: true           # one fused kernel for every tensor: a step of the base's Adam 1.19 -> 0.53 ms on this CPU (foreach), 1.97 ms single-tensor
  actor_lr: 3.0e-4
  critic_lr: 1.0e-3
  alpha_lr: 1.0e-3
replay_buffer:
  _target_: torchrl.data.TensorDictReplayBuffer
  storage:
    _target_: torchrl.data.LazyTensorStorage
    max_size: ${algo.buffer_size}
  sampler:
    _target_: torchrl.data.RandomSampler
  batch_size: ${algo.batch_size}
collector:
  _target_: torchrl.collectors.Collector
  _partial_: true         # env and policy come at run time
  frames_per_batch: ${algo.frames_per_batch}
  total_frames: ${algo.total_frames}
  init_random_frames: ${algo.init_random_frames}
  auto_register_policy_transforms: false
