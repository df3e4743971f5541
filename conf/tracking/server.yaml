# An MLflow tracking server shared by several machines: starts nothing, reads MLFLOW_TRACKING_URI
# (e.g. http://host:5000); the server decides where artifacts go.
defaults:
  - /schema/tracking/tracking@_here_
  - _self_

name: server
enabled: true
uri: ${oc.env:MLFLOW_TRACKING_URI,null}
artifact_location: null
experiment_prefix: styleshot
