# @package _global_
# low_entropy_n_step's control: the style weight at 0, so what the n-step target and entropy alone do is measured.
defaults: [low_entropy_n_step]
reward: {alpha: 0.0}
