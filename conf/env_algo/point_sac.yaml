# @package _global_
# SAC on the point env: small networks, and budgets of its own (`profile.*.point_sac`, the same at
# every profile: the learnability test is only worth its name at the budget where it was measured).
algo:
  total_frames: ${profile.budget.point_sac.total_frames}            # the base, on the task reward alone
  frames_per_batch: ${profile.budget.point_sac.frames_per_batch}
  init_random_frames: ${profile.budget.point_sac.init_random_frames}
  hidden_sizes: [64, 64]
  keep_best: false
finetune:
  total_frames: ${profile.finetune.point_sac.total_frames}          # 120 iterations of 50 frames
  frames_per_batch: ${profile.finetune.point_sac.frames_per_batch}
  learning_starts: 500
  critic_warmup_frames: 0
  schedule_scale: 0.25         # the paper's c_min 40 -> 10, c_max 400 -> 100 of the 120 iterations
