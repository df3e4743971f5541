"""`finetune.probe.task_constraint`: the style weight under a Lagrange multiplier for a return floor.

The fine-tune maximises the style reward subject to "each training episode's return ≥ floor × the
base's", as constrained RL does (dual ascent on λ ≥ 0, e.g. RCPO): after each episode that ends,
λ ← clip(λ + lr · (floor · B − R) / B, 0, λ_max), where R is the episode's env return and B the
reference, and the style weight of Eq. 3 becomes s_w(c) / (1 + λ). The Lagrangian
R_style + λ' · R_env is the same objective up to scale; dividing the style term keeps the reward's
scale, which the critic has already learnt, near the base's. Falling episodes are short, so a policy
that starts to fall raises λ fast; one that hops above the floor lowers it slowly.
"""

from __future__ import annotations

from tensordict import TensorDictBase

from styleshot import StyleshotError
from styleshot.reward.training import StyleTraining


class ReturnFloorMultiplier:
    """λ ≥ 0 for the constraint "episode return ≥ `floor` × `reference`", updated by dual ascent
    once per finished episode."""

    def __init__(self, reference: float, floor: float, lr: float, max_multiplier: float):
        self.reference, self.floor, self.lr, self.max_multiplier = max(float(reference), 1e-8), floor, lr, max_multiplier
        self.value, self.episodes, self.last_shortfall = 0.0, 0, 0.0

    def observe(self, returns: list[float]) -> None:
        """One ascent step per finished episode."""
        for episode_return in returns:
            self.last_shortfall = (self.floor * self.reference - episode_return) / self.reference
            self.value = min(max(self.value + self.lr * self.last_shortfall, 0.0), self.max_multiplier)
            self.episodes += 1

    def observe_batch(self, batch: TensorDictBase) -> None:
        """One ascent step per episode that ended in a collected batch (its `episode_reward` at the end)."""
        done = batch["next", "done"].squeeze(-1)
        self.observe(batch["next", "episode_reward"].squeeze(-1)[done].tolist())

    @property
    def scale(self) -> float:
        """What multiplies the scheduled style weight: 1 / (1 + λ)."""
        return 1.0 / (1.0 + self.value)

    def state_dict(self) -> dict:
        """The multiplier's value, its episode count and last shortfall (a resumed fine-tune goes on from them)."""
        return {"value": self.value, "episodes": self.episodes, "last_shortfall": self.last_shortfall}

    def load_state_dict(self, state: dict) -> None:
        self.value, self.episodes = float(state["value"]), int(state["episodes"])
        self.last_shortfall = float(state["last_shortfall"])


class ConstrainedSchedule:
    """The fine-tune's schedule times the multiplier's scale at the moment it is asked."""

    def __init__(self, schedule, multiplier: ReturnFloorMultiplier):
        self.schedule, self.multiplier = schedule, multiplier

    def __call__(self, iteration: int) -> float:
        return self.schedule(iteration) * self.multiplier.scale


class ConstrainedStyleTraining(StyleTraining):
    """`StyleTraining` whose style weight is divided by (1 + λ): each collected batch first updates λ
    from the episodes that ended in it, then is weighted (the loop mixes every minibatch with it)."""

    def __init__(self, transform, schedule, multiplier: ReturnFloorMultiplier, **kwargs):
        super().__init__(transform, ConstrainedSchedule(schedule, multiplier), **kwargs)
        self.multiplier = multiplier

    def state_dict(self) -> dict:
        return super().state_dict() | {"multiplier": self.multiplier.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.multiplier.load_state_dict(state["multiplier"])

    def start_iteration(self, iteration: int, batch: TensorDictBase) -> tuple[float, dict]:
        self.multiplier.observe_batch(batch)
        weight, metrics = super().start_iteration(iteration, batch)
        return weight, metrics | {"train/constraint_multiplier": self.multiplier.value,
                                  "train/constraint_shortfall": self.multiplier.last_shortfall,
                                  "train/constraint_episodes": float(self.multiplier.episodes)}


def check_constraint(cfg) -> None:
    """finetune.probe.task_floor (a share of the base's return, which keep_best also reads) and the constraint's settings."""
    if not 0 <= cfg.finetune.probe.task_floor <= 1:
        raise StyleshotError(f"finetune.probe.task_floor is a share of the base's return, from 0 to 1, got {cfg.finetune.probe.task_floor}.")
    if cfg.finetune.probe.constraint_lr <= 0 or cfg.finetune.probe.constraint_max <= 0:
        raise StyleshotError("finetune.probe.constraint_lr and finetune.probe.constraint_max must be above 0, got "
                             f"{cfg.finetune.probe.constraint_lr} and {cfg.finetune.probe.constraint_max}.")
    if cfg.finetune.probe.task_constraint and cfg.env.name == "overcooked":
        raise StyleshotError("finetune.probe.task_constraint reads one agent's episode return; env=overcooked scores a team: "
                             "set finetune.probe.task_constraint=false.")
    if cfg.finetune.probe.constraint_episodes < 1:
        raise StyleshotError(f"finetune.probe.constraint_episodes must be a whole number of episodes, 1 or more, "
                             f"got {cfg.finetune.probe.constraint_episodes}.")
