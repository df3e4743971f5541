# Style discriminator (stage=discriminator); `params` go to its constructor.
defaults:
  - /schema/discriminator/discriminator@_here_
  - _self_

name: kmeans_rf
window: ${reward.window}    # steps per window, the same as the style reward's
params: {}
