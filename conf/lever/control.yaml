# @package _global_
# The control: the same fine-tune with the style weight at 0 (what more training on the task alone does).
defaults: [paper]
reward: {alpha: 0.0}
