# @package _global_
# low_entropy_n_step_select whose replay buffer starts with the base's last 50k transitions, relabeled
# with the style reward (finetune.base_buffer_frames), not empty: the critics keep the data they were fitted
# on. Its control: low_entropy_n_step_replay_control.
defaults: [low_entropy_n_step_select]
finetune: {base_buffer_frames: 50000}
