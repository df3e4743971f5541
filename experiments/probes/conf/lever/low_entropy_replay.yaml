# @package _global_
# low_entropy_n_step_replay at a one-step TD target: the replayed base transitions are another policy's,
# so their 10-step returns are off-policy (session 15). Its control: low_entropy_replay_control.
defaults: [low_entropy_n_step_replay]
finetune: {probe: {n_steps: null}}  # the base's own (algo.n_steps: 1)
