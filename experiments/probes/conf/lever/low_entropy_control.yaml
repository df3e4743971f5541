# @package _global_
# low_entropy's control: the style weight at 0, so what the lower entropy alone does is measured.
defaults: [low_entropy]
reward: {alpha: 0.0}
