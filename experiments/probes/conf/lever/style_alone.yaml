# @package _global_
# The style reward alone (env weight 0): does SAC climb it when nothing competes with it?
defaults: [paper]
reward: {env_weight: 0.0}
