"""Target styles → z_target.

Every target is L2-normalised before use (paper 3.1: ||z_target||_2 = 1); the config keeps the raw
vector (`style.vector`), so `--cfg job style=mix_0011` shows [0, 0, 1, 1]. Singles and named styles
put 0.95 on the target and 0.05 elsewhere (App. D); pairs are the sum of two one-hots (4.4).
"""

from __future__ import annotations

import math
from typing import Optional, Sequence

import numpy as np

from styleshot import StyleshotError

SINGLE_ON, SINGLE_OFF = 0.95, 0.05


def single_style_vector(name: str, styles: Sequence[str]) -> list[float]:
    """The 0.95/0.05 vector of one named style, or a clear error naming the valid ones."""
    styles = list(styles)
    if name not in styles:
        raise StyleshotError(
            f"Unknown style '{name}' for this env: expected one of {', '.join(styles)}."
        )
    return [SINGLE_ON if s == name else SINGLE_OFF for s in styles]


def named_style_vector_or_none(name: str, *, _root_) -> Optional[list[float]]:
    """OmegaConf resolver: the vector if `name` is one of `env.styles`, else None (checked at run time)."""
    try:
        return single_style_vector(name, _root_.env.styles)
    except StyleshotError:
        return None


def normalise(vector: Sequence[float], styles: Sequence[str], what: str = "style.vector") -> np.ndarray:
    """Validate length, finiteness and sign of a raw target, and return it L2-normalised."""
    styles = list(styles)
    try:
        v = np.asarray(list(vector), dtype=np.float64)
    except (TypeError, ValueError):
        raise StyleshotError(f"{what} must be a list of numbers, got {vector!r}.") from None
    if v.ndim != 1 or v.shape[0] != len(styles):
        raise StyleshotError(
            f"{what} has {v.size} entries but this env has {len(styles)} styles "
            f"({', '.join(styles)}): give one number per style."
        )
    if not np.all(np.isfinite(v)) or np.any(v < 0):
        raise StyleshotError(f"{what} must hold finite, non-negative numbers, got {list(vector)}.")
    norm = float(np.linalg.norm(v))
    if norm == 0.0 or not math.isfinite(norm):
        raise StyleshotError(f"{what} is all zeros: at least one style must have a positive weight.")
    return v / norm


def resolve_target(style_cfg, styles: Sequence[str]) -> np.ndarray:
    """z_target (unit L2 norm) for a `style` config node, resolved against the env's styles."""
    kind = style_cfg.kind
    if kind == "named":
        return normalise(single_style_vector(style_cfg.name, styles), styles)
    if kind == "mix":
        pattern = style_cfg.name.removeprefix("mix_")
        if len(pattern) != len(styles):
            raise StyleshotError(
                f"style={style_cfg.name} has {len(pattern)} digits but this env has {len(styles)} "
                f"styles ({', '.join(styles)})."
            )
        return normalise(style_cfg.vector, styles)
    if kind == "vector":
        if style_cfg.vector is None:
            raise StyleshotError("style=vector needs style.vector=[...], one number per env style.")
        return normalise(style_cfg.vector, styles)
    if kind in ("demo", "random"):
        raise StyleshotError(f"style={kind} targets are made by the fine-tune stage (styleshot.stages.finetune).")
    raise StyleshotError(f"Unknown style kind '{kind}': expected mix, named, vector, demo or random.")
