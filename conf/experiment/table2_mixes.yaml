# @package _global_
# Table 2 (§4.4): the six two-style mixes, over the paper's seeds (paper App. E).
#   python -m styleshot.run experiment=table2_mixes -m [env=hopper profile=quick hydra/launcher=joblib]
#   python -m styleshot.report        (beside the paper's numbers in experiments/paper_tables.yaml)
# The base policy and the discriminators are built once (pipeline.seed) and shared by every job.
stage: finetune
hydra:
  sweeper:
    params:
      style: mix_1100,mix_1010,mix_1001,mix_0110,mix_0101,mix_0011
      seed: 42,56,73
