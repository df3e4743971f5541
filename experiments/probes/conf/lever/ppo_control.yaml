# @package _global_
# ppo's control: the same PPO fine-tune with the style weight at 0.
defaults: [ppo]
reward: {alpha: 0.0}
