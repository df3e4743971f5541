# @package _global_
# A 10-step scoring window (a GB fitted on 10-step windows); the grade and a demo's target stay at 40.
defaults: [paper]
finetune: {probe: {score_window: 10}}
