# @package _global_
# The paper's form (Alg. 3): alpha 0.4 times cos^2 of the 40-step window's z_hat, plus the env reward; SAC's own target entropy and TD(0).
reward: {alpha: 0.4, env_weight: 1.0, normalize: false, score_window: null, observe_style: false, observe_features: false, observe_action: false, credit: 0.0}
finetune: {target_entropy: null, n_steps: null, keep_best: false, task_constraint: false, base_buffer_frames: 0, base_buffer_n_steps: null, noise_correlation: 0.0}
