# Any target: style.vector=[0.2,0.3,0.8,0.3] (one entry per env style; L2-normalised before use).
defaults:
  - style_schema
  - _self_

name: vector
kind: vector
vector: ???
