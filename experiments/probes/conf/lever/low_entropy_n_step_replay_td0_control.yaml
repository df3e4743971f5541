# @package _global_
# low_entropy_n_step_replay_td0's control: the style weight at 0.
defaults: [low_entropy_n_step_replay_td0]
reward: {alpha: 0.0}
