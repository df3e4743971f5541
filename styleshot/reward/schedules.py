"""Style-weight schedules s_w(c), keyed on the training iteration c (one collector batch).

Each `schedule` config is a `_target_` node naming one of these classes; `make_schedule` builds it
and scales its iteration bounds to the profile's budget.
"""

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

    def scaled(self, scale: float) -> "LinearSchedule":
        """The same ramp over `scale` times the iterations (the smoke profile's short runs)."""
        c_min = round(self.c_min * scale)
        return LinearSchedule(self.w_min, self.w_max, c_min, max(round(self.c_max * scale), c_min + 1))


@dataclass(frozen=True)
class ConstantSchedule:
    """A fixed style weight w (paper Table 3)."""

    w: float | None = 0.6

    def __post_init__(self):
        if self.w is None:
            raise StyleshotError("schedule=constant needs schedule.w, the fixed style weight.")

    def __call__(self, iteration: int) -> float:
        return self.w

    def scaled(self, scale: float) -> "ConstantSchedule":
        return self


def make_schedule(cfg, scale: float = 1.0):
    """The schedule of a `schedule` config node (bounds checked as the user wrote them), scaled."""
    from hydra.errors import InstantiationException
    from hydra.utils import instantiate

    try:
        schedule = instantiate(cfg)
    except InstantiationException as exc:  # Hydra wraps the schedule's own one-sentence error
        if isinstance(exc.__cause__, StyleshotError):
            raise exc.__cause__ from None
        raise
    return schedule.scaled(scale)
