# @package _global_
# low_entropy_replay_observe_action's control: the style weight at 0.
defaults: [low_entropy_replay_observe_action]
reward: {alpha: 0.0}
