"""The job's z_target: from the config (a mix, a name, a vector, one of the unseen random vectors) or
from ONE demonstration, whose mean ẑ under the reward discriminator is the target (the one-shot case)."""

from __future__ import annotations

import numpy as np

from styleshot import StyleshotError
from styleshot.demo import infer_target
from styleshot.styles import resolve_target


def target_vector(cfg, model) -> tuple[np.ndarray, dict]:
    """z_target (unit L2 norm) and what to log about it; a demo's is inferred by `model`."""
    if cfg.style.kind == "demo":
        return infer_target(cfg.style.demo, model, cfg.env)
    if cfg.style.kind == "random":
        rng = np.random.default_rng(cfg.pipeline.seed)
        vectors = rng.random((cfg.style.count, len(cfg.env.styles)))
        if not 0 <= cfg.style.index < cfg.style.count:
            raise StyleshotError(f"style.index must lie in [0, {cfg.style.count}), got {cfg.style.index}.")
        v = vectors[cfg.style.index]
        return v / np.linalg.norm(v), {}
    return resolve_target(cfg.style, cfg.env.styles), {}
