# @package _global_
# A 10-step TD target for the critic (finetune.probe.n_steps): a window's style reaches the action 10 steps sooner.
defaults: [paper]
finetune: {probe: {n_steps: 10}}
