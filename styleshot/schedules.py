"""Style-weight schedules s_w(c), keyed on the training iteration c (one collector batch)."""

from __future__ import annotations

from dataclasses import dataclass

from styleshot import StyleshotError


@dataclass(frozen=True)
class LinearSchedule:
    """Eq. 2: s_w = w_min + (w_max - w_min)(c - c_min)/(c_max - c_min), clipped to [w_min, w_max]."""

    w_min: float = 0.1
    w_max: float = 1.0
    c_min: int = 40
    c_max: int = 400

    def __post_init__(self):
        if self.c_max <= self.c_min:
            raise StyleshotError(f"schedule.c_max ({self.c_max}) must be greater than schedule.c_min ({self.c_min}).")

    def __call__(self, iteration: int) -> float:
        frac = min(max((iteration - self.c_min) / (self.c_max - self.c_min), 0.0), 1.0)
        return self.w_min + (self.w_max - self.w_min) * frac


@dataclass(frozen=True)
class ConstantSchedule:
    """A fixed style weight w (paper Table 3)."""

    w: float = 0.6

    def __call__(self, iteration: int) -> float:
        return self.w


def make_schedule(cfg, scale: float = 1.0):
    """The schedule of a `schedule` config node; `scale` shrinks c_min/c_max (the smoke profile)."""
    if cfg.name == "linear":
        LinearSchedule(cfg.w_min, cfg.w_max, cfg.c_min, cfg.c_max)  # the user's bounds, checked unscaled
        c_min = round(cfg.c_min * scale)
        return LinearSchedule(cfg.w_min, cfg.w_max, c_min, max(round(cfg.c_max * scale), c_min + 1))
    if cfg.name == "constant":
        if cfg.w is None:
            raise StyleshotError("schedule=constant needs schedule.w, the fixed style weight.")
        return ConstantSchedule(cfg.w)
    raise StyleshotError(f"Unknown schedule '{cfg.name}': expected linear or constant.")
