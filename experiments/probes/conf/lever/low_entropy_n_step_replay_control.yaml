# @package _global_
# low_entropy_n_step_replay's control: the style weight at 0 (does the base's buffer alone keep the task?).
defaults: [low_entropy_n_step_replay]
reward: {alpha: 0.0}
