# @package _global_
# low_entropy_n_step_replay whose replayed base transitions keep a one-step TD target while the fine-tune's
# own frames take the 10-step one: the base's data anchors the task without off-policy 10-step returns,
# and one action's share of the window's style reaches its value through the next 10 steps' rewards.
# Its control: low_entropy_n_step_replay_td0_control.
defaults: [low_entropy_n_step_replay]
finetune: {probe: {base_buffer_n_steps: 1}}
