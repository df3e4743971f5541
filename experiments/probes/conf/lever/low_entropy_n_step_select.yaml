# @package _global_
# low_entropy_n_step, keeping the best periodic weights (finetune.probe.keep_best): the highest cos(ẑ, target)
# under the reward's discriminator among those keeping 0.9 × the base's return, sampled and mode.
# Its control: low_entropy_n_step_select_control.
defaults: [low_entropy_n_step]
finetune: {probe: {keep_best: true}}
