# A pair: the sum of two one-hots (paper 4.4). L2-normalised before use.
defaults:
  - /schema/style/style@_here_
  - _self_

name: mix_1010
kind: mix
vector: [1, 0, 1, 0]
