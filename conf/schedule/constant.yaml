# A fixed style weight (paper Table 3 uses 0.2, 0.6 and 1.0).
defaults:
  - /schema/schedule/constant@_here_
  - _self_

_target_: styleshot.reward.schedules.ConstantSchedule
w: 0.6
