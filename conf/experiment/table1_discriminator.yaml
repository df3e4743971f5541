# @package _global_
# Table 1 (paper §4.2): the three discriminators over the paper's seeds on one Hopper expert dataset.
#   python -m styleshot.run experiment=table1_discriminator -m      (profile=quick by default)
#   python -m styleshot.report                                        (the table beside the paper's)
# The dataset (base policy -> experts -> rollouts) is built once by the first job and reused.
defaults:
  - override /env: hopper
  - override /algo: sac
stage: discriminator
hydra:
  sweeper:
    params:
      discriminator: granular_ball,kmeans_rf,random_forest
      seed: 42,56,73
