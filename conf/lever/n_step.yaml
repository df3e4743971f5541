# @package _global_
# A 10-step TD target for the critic (finetune.n_steps): a window's style reaches the action 10 steps sooner.
defaults: [paper]
finetune: {n_steps: 10}
