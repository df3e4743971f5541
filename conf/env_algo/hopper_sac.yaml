# @package _global_
# SAC on Hopper: the style fine-tune's learning rate (all networks). A fine-tune of a hopping base at
# 3e-4 collapsed the task (the steering-reward issue's probes); 1e-4 kept it.
# Its replay buffer starts with the base's last transitions (profile.finetune.base_buffer_frames), relabeled
# with the style reward: from an empty buffer even the α-0 control unlearnt the 3,392 base (63 / 59), with the
# base's last 50k it kept it (3,430 / 3,435; RESULTS.md, session 14). `+lever=paper` pins the paper's empty buffer.
finetune:
  lr: 1.0e-4
  base_buffer_frames: ${profile.finetune.base_buffer_frames}
