# @package _global_
# low_entropy_n_step_select's control: the style weight at 0 (what the n-step target, the entropy and the
# selection alone do; the selection still scores the reward's discriminator's cos).
defaults: [low_entropy_n_step_select]
reward: {alpha: 0.0}
