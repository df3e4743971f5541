# @package _global_
# low_entropy and short_window together (target entropy -9, a 10-step scoring window); its control is
# low_entropy_control (with alpha 0 the scoring window does not matter).
defaults: [low_entropy]
finetune: {probe: {score_window: 10}}
