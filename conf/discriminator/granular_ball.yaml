# Style discriminator (stage=discriminator); `params` go to its constructor.
defaults:
  - discriminator_schema
  - _self_

name: granular_ball
window: ${reward.window}    # steps per window, the same as the style reward's
params: {}
