# @package _global_
# Table 2 (§4.4): the six two-style mixes, over the paper's seeds (paper App. E).
#   python -m styleshot.run experiment=table2_mixes -m [env=hopper profile=quick hydra/launcher=joblib]
#   python -m styleshot.report        (beside the paper's numbers in experiments/paper_tables.yaml)
# Each mix runs a fine-tune and the multi-task policy graded zero-shot on it (stage=baseline baseline=multitask):
# the report's Table 2 sets them side by side with the paper's win columns. `-m stage=finetune` runs the
# fine-tunes alone. The base policy, the discriminators and the multi-task policy are built once (pipeline.seed)
# and shared by every job.
defaults:
  - override /finetune/method: paper   # the paper's form (finetune/method=anchored on the command line: ours)
  - override /baseline: multitask
stage: finetune
hydra:
  sweeper:
    params:
      stage: finetune,baseline
      style: mix_1100,mix_1010,mix_1001,mix_0110,mix_0101,mix_0011
      seed: 42,56,73
