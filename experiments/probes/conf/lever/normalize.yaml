# @package _global_
# The style term times the env reward's running mean |r| per step: alpha is its largest share of the task's.
defaults: [paper]
finetune: {probe: {normalize: true}}
