# @package _global_
# SAC on Hopper: the style fine-tune's learning rate (all networks). A fine-tune of a hopping base at
# 3e-4 collapsed the task (the steering-reward issue's probes); 1e-4 kept it.
finetune:
  lr: 1.0e-4
