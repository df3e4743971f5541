# @package _global_
# SAC on the point env: small networks and budgets of its own, the same at every profile (the test
# is only worth its name at the budget where it was measured; experiments/README.md).
algo:
  total_frames: 4000           # the base, on the task reward alone
  frames_per_batch: 50
  init_random_frames: 1000
  hidden_sizes: [64, 64]
  keep_best: false
finetune:
  total_frames: 6000           # 120 iterations of 50 frames
  frames_per_batch: 50
  learning_starts: 500
  schedule_scale: 0.25         # the paper's c_min 40 -> 10, c_max 400 -> 100 of the 120 iterations
