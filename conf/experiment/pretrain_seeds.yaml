# @package _global_
# The base policy over the paper's seeds: python -m styleshot.run experiment=pretrain_seeds -m
stage: pretrain
hydra:
  sweeper:
    params:
      seed: 42,56,73
