# @package _global_
# The Hopper SAC default (the paper's reward, the base's last 50k transitions replayed) with each action's own
# share of its window's score added to its reward: finetune.probe.credit 1, i.e. 40 × [S(W_t) − S(W_t with a_t → the
# window's mean action)] (styleshot.reward.credit). Its control: replay_credit_control (the style weight at 0).
defaults: [paper]
finetune: {base_buffer_frames: 50000, probe: {credit: 1.0}}
