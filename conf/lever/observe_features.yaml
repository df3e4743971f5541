# @package _global_
# Actor and critic also read the running z_hat and the window's standardised features.
defaults: [paper]
reward: {observe_features: true}
