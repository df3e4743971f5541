"""Where runs and their outputs live: MLflow runs, sweeps and leases (`tracking`), and the build cache that
finds a stage's output by content key or builds it once under a lock (`cache`)."""
