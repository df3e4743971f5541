# @package _global_
# The paper's form (Alg. 3): alpha 0.4 times cos^2 of the 40-step window's z_hat, plus the env reward, an empty
# fine-tune buffer, no KL to the base; SAC's own target entropy and TD(0) (finetune.probe's defaults are the paper's form); its method.
defaults:
  - override /finetune/method: paper
reward: {alpha: 0.4, env_weight: 1.0, observe_style: false}
finetune: {base_buffer_frames: 0, start_kl: 0.0}
