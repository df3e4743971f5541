# Style discriminator: fitted in the discriminator stage (its issue brings the estimator).
defaults:
  - discriminator_schema
  - _self_

name: random_forest
window: 40
params: {}
