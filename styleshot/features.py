"""Segment features for the style discriminator (Hopper and Overcooked), written once in torch.

The same code serves the offline dataset (windows cut from recorded trajectories) and the online
reward (one window per env, many envs at once), so everything is batched over windows and every
window's features depend on that window alone: no normalisation across the batch happens here.
Scaling is the job of `Standardizer`, fitted on the train split only.

Hopper-v5 observation layout (11-d): z, torso angle, thigh/leg/foot angles, x velocity,
z velocity, torso angular velocity, thigh/leg/foot angular velocities. Actions: 3 torques in [-1, 1].
"""

from __future__ import annotations

import functools

import torch
from torch import Tensor

OBS_DIM, ACT_DIM = 11, 3
OBS_NAMES = ["z", "torso_angle", "thigh", "leg", "foot", "x_vel", "z_vel",
             "torso_angvel", "thigh_vel", "leg_vel", "foot_vel"]
ACT_NAMES = ["thigh", "leg", "foot"]
Z, TORSO_ANGLE, X_VEL = 0, 1, 5
N_BANDS = 4  # equal bands of the non-DC rfft bins
FLAT_TOL = 1e-6  # a signal whose centred amplitude is below this (relative) has no spectrum
MIN_WINDOW = 3  # the jerk needs three consecutive actions


def _names() -> list[str]:
    names = [f"obs_mean_{n}" for n in OBS_NAMES] + [f"obs_std_{n}" for n in OBS_NAMES]
    names += [f"act_mean_{n}" for n in ACT_NAMES] + [f"act_std_{n}" for n in ACT_NAMES]
    names += ["act_change_mean", "act_change_max", "act_jerk_mean", "act_energy_mean"]
    # Torso-angle and height mean/std, and x-velocity mean/std, are already obs_mean_*/obs_std_*:
    # only the statistics not in that block are added (no duplicated columns).
    names += ["torso_angle_abs_mean", "z_min"]
    for sig in [f"act_{n}" for n in ACT_NAMES] + ["torso_angle"]:
        names += [f"fft_{sig}_band{k}" for k in range(N_BANDS)]
    return names


HOPPER_FEATURE_NAMES: list[str] = _names()
HOPPER_FEATURE_DIM = len(HOPPER_FEATURE_NAMES)


def sliding_windows(x: Tensor, length: int, stride: int = 1) -> Tensor:
    """Windows [N, length, D] of a sequence x [T, D], N = (T - length) // stride + 1 (a view)."""
    if length < 1 or stride < 1:
        raise ValueError(f"sliding_windows needs length >= 1 and stride >= 1, got {length} and {stride}.")
    if x.ndim < 1:
        raise ValueError("sliding_windows needs a sequence with time as its first dimension, got a scalar.")
    if x.shape[0] < length:
        raise ValueError(
            f"The sequence has {x.shape[0]} steps, shorter than the window of {length}."
        )
    return x.unfold(0, length, stride).movedim(-1, 1)


def _check(obs: Tensor, act: Tensor) -> None:
    """One clear ValueError for each way the inputs of `hopper_features` can be wrong."""
    for what, t, dim in (("observations", obs, OBS_DIM), ("actions", act, ACT_DIM)):
        if not isinstance(t, Tensor):
            raise ValueError(f"{what} must be a torch.Tensor, got {type(t).__name__}.")
        if t.ndim != 3 or t.shape[-1] != dim:
            raise ValueError(f"{what} must have shape [batch, window, {dim}], got {list(t.shape)}.")
    if obs.shape[:2] != act.shape[:2]:
        raise ValueError(
            f"observations and actions must share [batch, window], got {list(obs.shape[:2])} "
            f"and {list(act.shape[:2])}."
        )
    if obs.shape[1] < MIN_WINDOW:
        raise ValueError(f"The window must have at least {MIN_WINDOW} steps, got {obs.shape[1]}.")
    for what, t in (("observations", obs), ("actions", act)):
        if not torch.isfinite(t).all():
            raise ValueError(f"{what} contain NaN or inf values.")


def band_shares(x: Tensor, n_bands: int = N_BANDS) -> Tensor:
    """Share of each signal's (non-DC) spectral power per frequency band: x [B, L, C] -> [B, C, n_bands].

    Scale-free (shares sum to 1); a flat signal, whose power is zero up to rounding, gives zeros.
    """
    centred = x - x.mean(dim=1, keepdim=True)
    power = torch.fft.rfft(centred, dim=1).abs().square()[:, 1:]  # [B, L//2, C], DC dropped
    bands = torch.stack([p.sum(dim=1) for p in torch.tensor_split(power, n_bands, dim=1)], dim=-1)
    total = bands.sum(dim=-1, keepdim=True)
    flat = centred.abs().amax(dim=1) <= FLAT_TOL * (1.0 + x.abs().amax(dim=1))  # [B, C]
    shares = bands / total.clamp_min(torch.finfo(bands.dtype).tiny)
    return torch.where(flat.unsqueeze(-1), torch.zeros_like(shares), shares)


def hopper_features(obs: Tensor, act: Tensor) -> Tensor:
    """Features [B, F] (float32, F = len(HOPPER_FEATURE_NAMES)) of windows obs [B, L, 11], act [B, L, 3].

    Temporal (means, stds, action change and jerk), kinematic (torso angle, height, forward
    velocity) and spectral (band shares of the actions and torso angle) descriptors, chosen so that
    the four styles (smooth, energy, posture, speed) each move some columns.
    """
    _check(obs, act)
    obs, act = obs.to(torch.float32), act.to(torch.float32)
    change = act.diff(dim=1).norm(dim=-1)  # ||a_t - a_{t-1}||, [B, L-1]
    jerk = act.diff(n=2, dim=1).norm(dim=-1)  # ||a_t - 2 a_{t-1} + a_{t-2}||, [B, L-2]
    angle = obs[..., TORSO_ANGLE]
    spectral = band_shares(torch.cat([act, angle.unsqueeze(-1)], dim=-1))  # [B, 4, N_BANDS]
    out = torch.cat([
        obs.mean(dim=1), obs.std(dim=1, correction=0),
        act.mean(dim=1), act.std(dim=1, correction=0),
        torch.stack([change.mean(dim=1), change.amax(dim=1), jerk.mean(dim=1),
                     act.square().sum(dim=-1).mean(dim=1),
                     angle.abs().mean(dim=1), obs[..., Z].amin(dim=1)], dim=-1),
        spectral.flatten(start_dim=1),
    ], dim=-1)
    assert out.shape[-1] == HOPPER_FEATURE_DIM
    return out


# ------------------------------------------------------------------ Overcooked

@functools.lru_cache(maxsize=1)
def overcooked_feature_names() -> tuple[str, ...]:
    """The columns of `overcooked_features` (a function: the event names come from the `overcooked`
    package, which Hopper runs need not import)."""
    from styleshot.envs.overcooked import HELD, event_types

    names = [f"act_{a}" for a in ("up", "down", "right", "left", "stay", "interact")]
    names += ["idle_ratio", "moved_ratio", "move_reversal_rate", "action_change_rate", "blocked_rate", "collision_rate"]
    names += ["partner_dist_mean", "partner_dist_std", "partner_dist_min", "partner_dist_max"]
    names += [f"held_{h}" for h in HELD]
    names += ["sparse_reward_rate", "shaped_reward_rate"] + [f"event_{e}_rate" for e in event_types()]
    return tuple(names)


def overcooked_features(records: Tensor, act: Tensor) -> Tensor:
    """Features [B, F] (float32) of the controlled player's windows: records [B, L, len(RECORD_FIELDS)]
    (its `info["record"]` at each step, styleshot.envs.overcooked) and actions [B, L] or [B, L, 1]
    (indices 0-5).

    Action-type histogram; idle (nothing about the player changed: place, facing, what it holds)
    and moved ratios; the rate of moves that undo the previous move (up then down, ...) and of
    actions that differ from the previous one (a planner repeats its moves along a path, a random
    player does not); blocked-move and collision rates; Manhattan distance to the partner (mean,
    std, min, max); the share of steps holding each object; reward and task-event rates.
    """
    from styleshot.envs.overcooked import FIELD, HELD, RECORD_FIELDS, RECORD_STATE

    if not isinstance(records, Tensor) or records.ndim != 3 or records.shape[-1] != len(RECORD_FIELDS):
        shape = list(records.shape) if isinstance(records, Tensor) else type(records).__name__
        raise ValueError(f"Overcooked records must have shape [batch, window, {len(RECORD_FIELDS)}], got {shape}.")
    act = act.reshape(act.shape[0], act.shape[1]) if isinstance(act, Tensor) and act.ndim == 3 else act
    if not isinstance(act, Tensor) or act.shape != records.shape[:2]:
        raise ValueError(f"Overcooked actions must have shape [batch, window] matching the records {list(records.shape[:2])}.")
    if records.shape[1] < 2:
        raise ValueError(f"The window must have at least 2 steps, got {records.shape[1]}.")
    if not torch.isfinite(records).all():
        raise ValueError("records contain NaN or inf values.")
    rec = records.to(torch.float32)
    col = lambda name: rec[..., FIELD[name]]  # noqa: E731
    actions = act.long().clamp(0, 5)
    histogram = torch.nn.functional.one_hot(actions, 6).float().mean(dim=1)
    where = rec[..., [FIELD["x"], FIELD["y"]]]
    self_state = rec[..., [FIELD["x"], FIELD["y"], FIELD["orientation"], FIELD["held"]]]
    idle = (self_state.diff(dim=1).abs().sum(-1) == 0).float().mean(dim=1)
    moved = (where.diff(dim=1).abs().sum(-1) > 0).float().mean(dim=1)
    before, now = actions[:, :-1], actions[:, 1:]
    reversal = ((before < 4) & (now < 4) & ((now ^ 1) == before)).float().mean(dim=1)  # up/down 0/1, right/left 2/3
    change = (now != before).float().mean(dim=1)
    dist = (where - rec[..., [FIELD["partner_x"], FIELD["partner_y"]]]).abs().sum(-1)
    held = torch.nn.functional.one_hot(col("held").long().clamp(0, len(HELD) - 1), len(HELD)).float().mean(dim=1)
    events = rec[..., len(RECORD_STATE):].mean(dim=1)
    out = torch.cat([
        histogram,
        torch.stack([idle, moved, reversal, change, col("blocked").mean(1), col("collision").mean(1),
                     dist.mean(1), dist.std(1, correction=0), dist.amin(1), dist.amax(1)], dim=-1),
        held,
        torch.stack([col("sparse_reward").mean(1), col("shaped_reward").mean(1)], dim=-1),
        events,
    ], dim=-1)
    assert out.shape[-1] == len(overcooked_feature_names())
    return out


class Standardizer:
    """Per-column (x - mean) / std, fitted on the train split only and saved with the model.

    The std has a floor (`eps`), so a constant column maps to 0 instead of inf/NaN.
    """

    def __init__(self, eps: float = 1e-6):
        self.eps = float(eps)
        self.mean: Tensor | None = None
        self.std: Tensor | None = None

    def fit(self, features: Tensor) -> "Standardizer":
        """Column mean and (floored) std of features [N, F]; returns self."""
        if features.ndim != 2 or features.shape[0] < 1:
            raise ValueError(f"Standardizer.fit needs features of shape [N >= 1, F], got {list(features.shape)}.")
        if not torch.isfinite(features).all():
            raise ValueError("Standardizer.fit got features with NaN or inf values.")
        f64 = features.to(torch.float64)  # exact mean of a constant column, so it maps to exactly 0
        self.mean = f64.mean(dim=0).to(torch.float32)
        self.std = f64.std(dim=0, correction=0).clamp_min(self.eps).to(torch.float32)
        return self

    @property
    def width(self) -> int | None:
        return None if self.mean is None else self.mean.shape[0]

    def transform(self, features: Tensor) -> Tensor:
        """Standardised features [N, F] (float32), on the device of the input."""
        if self.mean is None or self.std is None:
            raise ValueError("The Standardizer is not fitted: call fit(train_features) first.")
        if features.ndim != 2 or features.shape[1] != self.width:
            raise ValueError(
                f"The Standardizer was fitted on {self.width} features, got shape {list(features.shape)}."
            )
        mean, std = self.mean.to(features.device), self.std.to(features.device)
        return (features.to(torch.float32) - mean) / std

    def state_dict(self) -> dict:
        """Plain tensors and a float, loadable with torch.load(weights_only=True)."""
        if self.mean is None or self.std is None:
            raise ValueError("The Standardizer is not fitted: there is no state to save.")
        return {"mean": self.mean.clone(), "std": self.std.clone(), "eps": self.eps}

    @classmethod
    def from_state_dict(cls, d: dict) -> "Standardizer":
        """The Standardizer whose state_dict() is d."""
        missing = {"mean", "std", "eps"} - set(d)
        if missing:
            raise ValueError(f"Standardizer state is missing {', '.join(sorted(missing))}.")
        mean, std = torch.as_tensor(d["mean"], dtype=torch.float32), torch.as_tensor(d["std"], dtype=torch.float32)
        if mean.ndim != 1 or mean.shape != std.shape:
            raise ValueError(
                f"Standardizer state needs 1-d mean and std of one width, got {list(mean.shape)} and {list(std.shape)}."
            )
        s = cls(eps=float(d["eps"]))
        s.mean, s.std = mean, std
        return s
