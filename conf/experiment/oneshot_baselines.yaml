# @package _global_
# One-shot (§3, beyond Fig. 4): from each expert's ONE recorded demonstration, the one-shot style reward (a fine-tune
# toward the demo's inferred ẑ) against one-shot BC (a clone of that demo's 1,000 pairs), over the paper's seeds.
# Record the four demos first, one sampled episode of each chain expert (built if missing):
#   for s in smooth energy posture speed; do python -m styleshot.demo record --expert $s --out demos/$s.h5 --seed 1; done
#   python -m styleshot.run experiment=oneshot_baselines -m [profile=quick hydra/launcher=joblib]
#   python -m styleshot.report        (a row per demo: Original RL, BC, the fine-tune; the paired gains; the bars)
# GAIL from the same demo: `-m stage=baseline baseline=gail` (the fine-tune's budget, so as slow as it).
defaults:
  - override /finetune/method: paper   # the paper's form (finetune/method=anchored on the command line: ours)
  - override /baseline: bc
  - override /style: demo
stage: finetune
style:
  demo: demos/smooth.h5
hydra:
  sweeper:
    params:
      stage: finetune,baseline
      style.demo: demos/smooth.h5,demos/energy.h5,demos/posture.h5,demos/speed.h5
      seed: 42,56,73
