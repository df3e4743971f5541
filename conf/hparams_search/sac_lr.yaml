# @package _global_
# A grid over SAC's critic and actor learning rates: python -m styleshot.run stage=pretrain hparams_search=sac_lr -m
hydra:
  sweeper:
    params:
      algo.optim.critic_lr: 3e-4,1e-3
      algo.optim.actor_lr: 3e-4,1e-3
      seed: 42,56,73
