# Behaviour cloning (paper Fig. 4): `stage=baseline baseline=bc style=smooth` clones the smooth expert's
# train-split trajectories; `style=demo style.demo=PATH` clones that one demonstration (one-shot BC).
defaults:
  - /schema/baseline/bc@_here_
  - _self_

name: bc
from_scratch: false          # true: fresh weights, not the base policy's
epochs: ${profile.baseline.bc.epochs}
min_updates: ${profile.baseline.bc.min_updates}
batch_size: 256
lr: 3.0e-4
