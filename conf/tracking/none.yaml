# Tracking off (tests): nothing is written to MLflow.
defaults:
  - tracking_schema
  - _self_

name: none
enabled: false
uri: null
artifact_location: null
