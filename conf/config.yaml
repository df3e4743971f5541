# styleshot: the defaults list. `experiment=NAME` comes last so a recipe overrides the base.
defaults:
  - config_schema
  - env: hopper
  - algo: sac
  - style: mix_0011
  - discriminator: granular_ball
  - schedule: linear
  - profile: quick
  - tracking: mlflow
  - _self_
  - optional experiment: null
  - optional hparams_search: null

stage: finetune      # pretrain | finetune (later: experts, collect, discriminator, evaluate)
seed: 42             # this job's seed
pipeline:
  seed: 42           # prerequisites' seed; `pipeline.seed=${seed}` gives one chain per seed
resume: null         # path to a checkpoint .pt written by a previous run
device: cpu
threads: 1            # torch intra-op threads (1: small MLPs gain nothing from more, and oversubscribed cores cost 10x); 0 = torch default

hydra:
  job:
    config:
      override_dirname:
        exclude_keys: [seed]
  callbacks:
    mlflow_sweep:
      _target_: styleshot.tracking.SweepCallback
