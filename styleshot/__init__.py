"""styleshot: one-shot style personalization of RL agents (Hydra + TorchRL + MLflow)."""

__version__ = "0.1.0"


class StyleshotError(Exception):
    """A user's mistake: printed as one sentence, never as a traceback."""
