# A single style: 0.95 on the target, 0.05 elsewhere (paper App. D). L2-normalised before use.
defaults:
  - /schema/style/style@_here_
  - _self_

name: mix_0100
kind: mix
vector: [0.05, 0.95, 0.05, 0.05]
