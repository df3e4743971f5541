# @package _global_
# replay_credit's control: the style weight at 0 (the credit then weighs nothing either).
defaults: [replay_credit]
reward: {alpha: 0.0}
