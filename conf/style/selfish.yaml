# A named style, resolved against the env's `styles`: 0.95 on it, 0.05 elsewhere (App. D).
defaults:
  - /schema/style/style@_here_
  - _self_

name: selfish
kind: named
vector: ${named_style_vector:selfish}
