# @package _global_
# Actor and critic also read the running z_hat of the window that ends at the last action.
defaults: [paper]
reward: {observe_style: true}
