# @package _global_
# low_entropy_n_step_select with the style weight under a Lagrange multiplier (finetune.probe.task_constraint):
# each training episode below 0.9 × the base's mode return lowers the style weight, one above it raises
# it back. Its control: low_entropy_n_step_select_control (at α 0 the multiplier has nothing to scale).
defaults: [low_entropy_n_step_select]
finetune: {probe: {task_constraint: true}}
