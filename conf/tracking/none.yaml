# Tracking off (tests): nothing is written to MLflow.
defaults:
  - /schema/tracking/tracking@_here_
  - _self_

name: none
enabled: false
uri: null
artifact_location: null
