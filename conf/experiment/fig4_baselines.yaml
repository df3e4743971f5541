# @package _global_
# Fig. 4 (§4.3): behaviour cloning and Original RL beside the fine-tune, per single style, over the paper's seeds.
#   python -m styleshot.run experiment=fig4_baselines -m [env=hopper profile=quick hydra/launcher=joblib]
#   python -m styleshot.report        (the Fig. 4 table, the paired gains and the two bar charts)
# Each style runs a fine-tune (stage=finetune; its eval/base/* grades the base: Original RL) and a BC clone of
# that style's expert trajectories (stage=baseline), graded alike. With Table 5's fine-tunes in the store already,
# `-m stage=baseline` runs the clones alone; `styleshot.report sweep=TABLE5_ID,BC_ID` joins the two sweeps.
defaults:
  - override /finetune/method: paper   # the paper's form (finetune/method=anchored on the command line: ours)
  - override /baseline: bc
stage: baseline
hydra:
  sweeper:
    params:
      stage: finetune,baseline
      style: smooth,energy,posture,speed
      seed: 42,56,73
