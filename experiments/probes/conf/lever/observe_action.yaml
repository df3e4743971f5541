# @package _global_
# Actor and critic also read the running z_hat and the last action taken: an action change, which the
# smooth and energy features are made of, is then a function of what they read.
defaults: [paper]
finetune: {probe: {observe_action: true}}
