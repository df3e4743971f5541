# A fixed style weight (paper Table 3 uses 0.2, 0.6 and 1.0).
defaults:
  - schedule_schema
  - _self_

name: constant
w: 0.6
