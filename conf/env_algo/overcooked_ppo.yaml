# @package _global_
# PPO on Overcooked (MAPPO: a shared categorical policy for both chefs and a centralised critic),
# with Overcooked-AI's usual choices: lr 1e-3, GAE lambda 0.98, an entropy bonus, and shaped rewards
# that fade out linearly over training so the team ends up optimising deliveries alone.
algo:
  total_frames: ${profile.budget.overcooked_ppo.total_frames}
  frames_per_batch: ${profile.budget.overcooked_ppo.frames_per_batch}
  epochs: 8
  minibatch_size: 800
  hidden_sizes: [64, 64]
  share_params: true
  centralised_critic: true
  shaping_anneal_frames: ${algo.total_frames}
  anneal_lr: false
  # One game an evaluation: from the layout's fixed start the mode policy plays the same game every time
  # (eval/return_std 0 at every evaluation of every quick team); ten took 56 % of a batched team's wall.
  eval_episodes: 1
  loss:
    entropy_coeff: 0.01
    normalize_advantage_exclude_dims: [-2]   # statistics per agent
  value_estimator:
    lmbda: 0.98
  optim:
    lr: 1.0e-3
finetune:   # the style fine-tune of player 0 (its own weights; the partner stays the base team's)
  total_frames: ${profile.finetune.overcooked_ppo.total_frames}
  frames_per_batch: ${profile.finetune.overcooked_ppo.frames_per_batch}
