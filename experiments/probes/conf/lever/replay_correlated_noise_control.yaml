# @package _global_
# replay_correlated_noise's control: the style weight at 0.
defaults: [replay_correlated_noise]
reward: {alpha: 0.0}
