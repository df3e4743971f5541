# A laptop: the whole chain (`make run`) on 2 CPU cores: 100k SAC steps of pretraining (CleanRL's
# settings, a batch of 100 frames then 100 updates) for each of 2 candidates side by side, 10k per expert,
# a 22k-step fine-tune.
defaults:
  - /schema/profile/profile@_here_
  - _self_

name: quick
budget:
  sac: {total_frames: 100000, frames_per_batch: 100, init_random_frames: 5000, candidates: 2}   # 100 updates a batch: the policy collects fresh; the base: the best of 2 seeds' builds, side by side
  ppo: {total_frames: 200000, frames_per_batch: 2048}
  overcooked_ppo: {total_frames: 600000, frames_per_batch: 4000, num_envs: 250}   # games stepped at once (16 steps each a batch; 1: 3x slower, Table 1 as seed-bound; RESULTS)
  point_sac: {total_frames: 4000, frames_per_batch: 50, init_random_frames: 1000}   # the learnability test's base (every profile)
expert_frames: 10000       # per Hopper style, warm-started from the base policy
expert_jobs: 2           # missing experts built 2 at a time, one process and one thread each
candidate_jobs: 2        # base candidates (algo.candidates) built 2 at a time, one process and one thread each
expert_lr: 1.0e-4        # every rate of an expert's SAC (at the algo's rates the task collapsed)
expert_learning_starts: 1000       # the base's own frames before an expert's first update
expert_critic_warmup_frames: 2000  # then its critics learn the shaped reward before its actor moves
trajectories_per_style: 50   # stage=collect: expert rollouts per style in the dataset
finetune:                # stage=finetune (an iteration is one collector batch)
  sac: {total_frames: 22000, frames_per_batch: 50}
  ppo: {total_frames: 230400, frames_per_batch: 512}
  overcooked_ppo: {total_frames: 180000, frames_per_batch: 400}   # 450 iterations
  point_sac: {total_frames: 6000, frames_per_batch: 50}   # the learnability test's fine-tune (every profile)
  schedule_scale: 1.0    # 440 SAC / 450 PPO iterations: the weight reaches w_max at 400
  learning_starts: 1000  # SAC: no update on a near-empty buffer (its first 20 batches only collect)
  critic_warmup_frames: 2000   # SAC: then the critics learn the style reward before the actor moves
  base_buffer_frames: 50000    # SAC on Hopper: the fine-tune's buffer starts with the base's last 50k transitions
baseline:                # stage=baseline: behaviour cloning's passes over the expert pairs (one demo: min_updates steps)
  bc: {epochs: 20, min_updates: 2000}
  multitask: {total_frames: 66000}   # the multi-task policy's training frames
eval_episodes: 10
eval_every_frames: 5000
checkpoint_every_batches: 100   # every 10k frames of a SAC base (the buffer travels with it)
max_episode_steps: null
terminate_when_unhealthy: true
progress: true
video: true            # media/rollout.gif of each graded run (profile.video=false: none)
video_steps: 300
video_every: 2
