# @package _global_
# Actor and critic also read the running z_hat and the window's standardised features.
defaults: [paper]
finetune: {probe: {observe_features: true}}
