# @package _global_
# low_entropy_replay whose actor and critic also read the running z_hat and the last action
# (finetune.probe.observe_action; the replayed transitions get both as collection would have written them).
# Its control: low_entropy_replay_observe_action_control (the same inputs, the style weight at 0).
defaults: [low_entropy_replay]
finetune: {probe: {observe_action: true}}
