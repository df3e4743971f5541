# @package _global_
# low_entropy and n_step together (target entropy -9, a 10-step TD target); its control is
# low_entropy_n_step_control.
defaults: [low_entropy]
finetune: {probe: {n_steps: 10}}
