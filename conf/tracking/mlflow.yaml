# Embedded MLflow store: an sqlite database and its artifacts under mlruns/ of the launch directory.
# Any MLflow URI works instead: tracking.uri=http://host:5000, tracking.uri=postgresql://...
defaults:
  - /schema/tracking/tracking@_here_
  - _self_

name: mlflow
enabled: true
uri: sqlite:///${launch_dir:}/mlruns/mlflow.db
artifact_location: null   # null: beside the sqlite database (mlruns/artifacts), wherever tracking.uri puts it
experiment_prefix: styleshot
