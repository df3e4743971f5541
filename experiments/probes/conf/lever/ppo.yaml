# @package _global_
# An on-policy fine-tune: PPO (GAE over returns, lambda 0.95) from the SAC base's actor, a fresh critic
# fitted alone for finetune.critic_warmup_frames, at profile.finetune.ppo's budget (quick: 450 batches of 512).
defaults: [paper]
finetune: {algo: ppo}
