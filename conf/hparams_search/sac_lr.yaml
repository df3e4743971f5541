# @package _global_
# A grid over SAC's learning rate: python -m styleshot.run stage=pretrain hparams_search=sac_lr -m
hydra:
  sweeper:
    params:
      algo.optim.lr: 1e-4,3e-4,1e-3
      seed: 42,56,73
