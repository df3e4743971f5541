# One of the unseen random target vectors of paper 4.4, by index (and pipeline seed).
defaults:
  - /schema/style/style@_here_
  - _self_

name: random
kind: random
index: 0
count: 200
