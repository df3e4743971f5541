"""Pipeline stages: each module has `run(cfg)` for a job and, where later stages need it, `ensure(cfg)`."""
