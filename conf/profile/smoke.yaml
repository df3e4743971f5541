# Seconds: tests and CI. Early termination off and short episodes, so 40-step windows always exist.
defaults:
  - /schema/profile/profile@_here_
  - _self_

name: smoke
budget:
  sac: {total_frames: 400, frames_per_batch: 100, init_random_frames: 200}
  ppo: {total_frames: 1024, frames_per_batch: 256}
  overcooked_ppo: {total_frames: 8000, frames_per_batch: 800, num_envs: 8}   # 20 Overcooked episodes of 400 steps, 8 games at once
  point_sac: {total_frames: 4000, frames_per_batch: 50, init_random_frames: 1000}   # the learnability test's base (every profile)
expert_frames: 1000      # per Hopper style, warm-started from the base policy (enough to tell styles apart)
expert_jobs: 1           # missing experts built 1 at a time, one process and one thread each
candidate_jobs: 1        # base candidates (algo.candidates) built 1 at a time, one process and one thread each
trajectories_per_style: 20   # stage=collect: expert rollouts per style in the dataset
finetune:                # stage=finetune (an iteration is one collector batch)
  sac: {total_frames: 400, frames_per_batch: 20}
  ppo: {total_frames: 1024, frames_per_batch: 64}
  overcooked_ppo: {total_frames: 4000, frames_per_batch: 200}   # 20 iterations
  point_sac: {total_frames: 6000, frames_per_batch: 50}   # the learnability test's fine-tune (every profile)
  schedule_scale: 0.04   # c_min 40 -> 2, c_max 400 -> 16 of the 20 iterations
  learning_starts: 100   # SAC: the first 5 batches only collect
  critic_warmup_frames: 0      # SAC: the smoke learning test was measured without a critic warm-up
  base_buffer_frames: 0        # SAC on Hopper: an empty buffer (the smoke tests were measured so; one test replays)
baseline:                # stage=baseline: behaviour cloning's passes (one demo: min_updates steps)
  bc: {epochs: 10, min_updates: 20}
  multitask: {total_frames: 400}   # the multi-task policy's training frames
eval_episodes: 2
eval_every_frames: 0
checkpoint_every_batches: 2
max_episode_steps: 60
terminate_when_unhealthy: false
progress: false
video: true            # media/rollout.gif of each graded run (profile.video=false: none)
video_steps: 60
video_every: 6
