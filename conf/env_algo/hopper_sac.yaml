# @package _global_
# SAC on Hopper: the style fine-tune's learning rate. The base trains at 1e-3 (Tianshou's settings);
# a fine-tune from a hopping base at 3e-4 collapsed the task (the steering-reward issue), 1e-4 kept it.
finetune:
  lr: 1.0e-4
