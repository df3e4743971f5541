"""Training algorithms: one module each with `make_*` factories and one explicit loop."""
