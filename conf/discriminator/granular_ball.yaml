# Style discriminator (stage=discriminator); `params` go to its constructor.
defaults:
  - /schema/discriminator/discriminator@_here_
  - _self_

name: granular_ball
window: ${reward.window}    # steps per window, the same as the style reward's
params: {}
