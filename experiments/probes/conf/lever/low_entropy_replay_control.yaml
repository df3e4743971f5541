# @package _global_
# low_entropy_replay's control: the style weight at 0.
defaults: [low_entropy_replay]
reward: {alpha: 0.0}
