# Style discriminator: fitted in the discriminator stage (its issue brings the estimator).
defaults:
  - discriminator_schema
  - _self_

name: kmeans_rf
window: 40
params: {}
