# @package _global_
# The Hopper SAC default (the paper's reward, the base's last 50k transitions replayed) with exploration noise
# correlated in time: an AR(1) of correlation 0.95 (a time constant of 20 steps, half the 40-step window), so
# a window's statistics move under exploration. Its control: replay_correlated_noise_control. It correlates the
# policy's own draws, so it collects in the `policy` action regime.
defaults: [paper]
finetune: {base_buffer_frames: 50000, probe: {noise_correlation: 0.95}}
env: {action_regime: policy}
