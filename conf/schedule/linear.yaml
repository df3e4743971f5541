# Eq. 2: s_w = w_min + (w_max - w_min) (c - c_min) / (c_max - c_min), clipped; c = training iteration.
defaults:
  - /schema/schedule/linear@_here_
  - _self_

_target_: styleshot.reward.schedules.LinearSchedule
w_min: 0.1
w_max: 1.0
c_min: 40
c_max: 400
