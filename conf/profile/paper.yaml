# The paper's budgets (1M SAC steps for a Hopper base policy).
defaults:
  - /schema/profile/profile@_here_
  - _self_

name: paper
budget:
  sac: {total_frames: 1000000, frames_per_batch: 1000, init_random_frames: 5000}
  ppo: {total_frames: 1000000, frames_per_batch: 2048}
  overcooked_ppo: {total_frames: 5000000, frames_per_batch: 12000, num_envs: 250}   # 48 steps of each game a batch
  point_sac: {total_frames: 4000, frames_per_batch: 50, init_random_frames: 1000}   # the learnability test's base (every profile)
expert_frames: 200000       # per Hopper style, warm-started from the base policy
expert_jobs: 2           # missing experts built 2 at a time, one process and one thread each
candidate_jobs: 2        # base candidates (algo.candidates) built 2 at a time, one process and one thread each
expert_lr: 1.0e-4        # as quick (not measured at this budget)
expert_learning_starts: 5000       # as the fine-tune's (not measured at this budget)
expert_critic_warmup_frames: 10000
trajectories_per_style: 200   # stage=collect: expert rollouts per style in the dataset
finetune:                # stage=finetune (an iteration is one collector batch)
  sac: {total_frames: 220000, frames_per_batch: 500}
  ppo: {total_frames: 1024000, frames_per_batch: 2048}
  overcooked_ppo: {total_frames: 1000000, frames_per_batch: 2000}   # 500 iterations
  point_sac: {total_frames: 6000, frames_per_batch: 50}   # the learnability test's fine-tune (every profile)
  schedule_scale: 1.0    # 440 SAC / 500 PPO iterations
  learning_starts: 5000  # SAC: the first 10 batches only collect (SB3 zoo's learning_starts scale)
  critic_warmup_frames: 10000  # SAC: critic-only updates first (not measured at this budget)
  base_buffer_frames: 50000    # SAC on Hopper: the fine-tune's buffer starts with the base's last 50k transitions
baseline:                # stage=baseline: behaviour cloning's passes over the expert pairs (one demo: min_updates steps)
  bc: {epochs: 50, min_updates: 5000}
  multitask: {total_frames: 300000}   # the multi-task policy's training frames
eval_episodes: 10
eval_every_frames: 50000
checkpoint_every_batches: 20
max_episode_steps: null
terminate_when_unhealthy: true
progress: true
video: true            # media/rollout.gif of each graded run (profile.video=false: none)
video_steps: 400
video_every: 2
