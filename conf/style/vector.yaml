# Any target: style.vector=[0.2,0.3,0.8,0.3] (one entry per env style; L2-normalised before use).
defaults:
  - /schema/style/style@_here_
  - _self_

name: vector
kind: vector
vector: ???
