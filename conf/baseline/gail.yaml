# GAIL (beyond the paper): `stage=baseline baseline=gail style=smooth` fine-tunes the base with SAC at the
# fine-tune's budget and schedule, on α · D(s, a) in place of the style reward, D (TorchRL's GAILLoss) telling
# the smooth expert's train-split pairs (style=demo: the one demo's) from the policy's.
defaults:
  - /schema/baseline/gail@_here_
  - _self_

name: gail
hidden_sizes: [256, 256]
lr: 3.0e-4
updates_per_batch: 2       # D's steps per collected batch (50 frames at quick)
warmup_updates: 500        # D's steps on the replayed base transitions first
batch_size: 256
grad_penalty: 10.0
