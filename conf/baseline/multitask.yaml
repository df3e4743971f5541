# The multi-task style-conditioned policy (paper Table 2, Figs. 5-6): one SAC policy π(a | s, z) for every target,
# fine-tuned from the base with the style reward toward a target drawn per episode, built once per pipeline.
# `stage=baseline baseline=multitask style=mix_0011` grades it zero-shot toward that target.
defaults:
  - /schema/baseline/multitask@_here_
  - _self_

name: multitask
total_frames: ${profile.baseline.multitask.total_frames}
named_share: 0.5             # episodes asking for a named target (a single style or a pair); the rest a Dirichlet(1) draw
