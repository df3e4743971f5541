"""Hopper-v5 through TorchRL's GymEnv, with the transforms SAC and PPO need.

obs[0] is the torso height, obs[1] the torso angle, obs[5] the forward velocity; actions are 3-d
torques in [-1, 1]. The four style shapings (paper App. B / C.2) are reward terms added on top of
the env reward, to train one expert per style; their coefficients live in `conf/env/hopper.yaml`:

- smooth:  −w · Σ|a_t − a_{t−1}|^p        (p = `power`, 2 unless set; no penalty on the first step of an episode)
- energy:  −w · ‖a_t‖²
- posture: +w_angle · max(0, 1 − |θ_{t+1}| / angle_scale) − w_height · |z_{t+1} − target_height|
- speed:   +w · ẋ_{t+1}                   (on top of Hopper's own forward reward)

A style's `gym_kwargs` (`env.shaping.STYLE.gym_kwargs`) are Hopper-v5's own arguments for that expert's
training env only: its reward weights (`ctrl_cost_weight`, `forward_reward_weight`, `healthy_reward`) and its
termination (`healthy_angle_range`, within v5's ±0.2 rad). Its `frames_scale` multiplies that expert's budget
(`profile.expert_frames`). Every graded rollout plays the plain v5 env.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torchrl.data import Unbounded
from torchrl.envs import Compose, DoubleToFloat, GymEnv, RewardSum, StepCounter, Transform, TransformedEnv

from styleshot import StyleshotError

Z, ANGLE, X_VEL = 0, 1, 5

# env settings that judge rollouts and never change them (env.statistics names each style's): out of every content key.
JUDGING_KEYS = ("statistics", "style_margin", "expert_return_floor")
# env settings of how style rollouts act (collected, graded, a styled loop's collection): out of the base's key.
REGIME_KEYS = ("action_regime", "regime_noise")
# env settings of the constrained experts (`stages.experts.ConstrainedExpert`): in the experts' keys, not the base's.
CONSTRAINT_KEYS = ("expert_constraint", "expert_constraint_margin", "expert_constraint_lr", "expert_constraint_init",
                   "expert_constraint_max", "expert_constraint_return_floor", "expert_constraint_floor_lr")
# The behaviour statistics (`behaviour_statistics`), and whether a lower value is more of the style that names it.
LOWER_IS_MORE = {"action_change": True, "energy": True, "abs_angle": True, "x_vel": False}


def check_judging(env_cfg) -> None:
    """`env.statistics` names one known statistic per style; the margins are shares from 0 up."""
    stats = dict(env_cfg.get("statistics") or {})
    if set(stats) != set(env_cfg.styles):
        raise StyleshotError(f"env.statistics must name one statistic for each style ({', '.join(env_cfg.styles)}), "
                             f"got {', '.join(stats) or 'none'}.")
    for style, stat in stats.items():
        if stat not in LOWER_IS_MORE:
            raise StyleshotError(f"env.statistics.{style}='{stat}' is not a behaviour statistic: expected one of "
                                 f"{', '.join(LOWER_IS_MORE)}.")
    if not 0 <= env_cfg.style_margin < 1:
        raise StyleshotError(f"env.style_margin is the share an expert must beat the base by, from 0 up to but not "
                             f"including 1, got {env_cfg.style_margin}.")
    if env_cfg.expert_return_floor < 0:
        raise StyleshotError(f"env.expert_return_floor is a share of the base's return, 0 or more, got {env_cfg.expert_return_floor}.")
    for key in ("expert_constraint_margin", "expert_constraint_lr", "expert_constraint_init", "expert_constraint_max",
                "expert_constraint_return_floor", "expert_constraint_floor_lr"):
        if not env_cfg[key] > 0:
            raise StyleshotError(f"env.{key} must be a number above 0, got {env_cfg[key]}.")
    if env_cfg.expert_constraint and env_cfg.style_margin + env_cfg.expert_constraint_margin >= 1:
        raise StyleshotError(f"env.style_margin + env.expert_constraint_margin is the share a constrained expert's statistic "
                             f"moves from the base's, below 1, got {env_cfg.style_margin + env_cfg.expert_constraint_margin:.2f}.")
    for style in env_cfg.get("shaping") or {}:
        shaping_gym_kwargs(env_cfg, style)
        scale = ((env_cfg.get("shaping") or {}).get(style) or {}).get("frames_scale", 1.0)
        if not (isinstance(scale, (int, float)) and scale > 0):
            raise StyleshotError(f"env.shaping.{style}.frames_scale is that expert's budget as a multiple of "
                                 f"profile.expert_frames, a number above 0, got {scale}.")
    power = (env_cfg.get("shaping") or {}).get("smooth", {}).get("power", 2.0)
    if not (isinstance(power, (int, float)) and power > 0):
        raise StyleshotError(f"env.shaping.smooth.power is the exponent of the smooth expert's |a_t - a_t-1| penalty, "
                             f"a number above 0, got {power}.")
    if not env_cfg.regime_noise > 0:
        raise StyleshotError(f"env.regime_noise is the mode_noise regime's standard deviation in action units, above 0, "
                             f"got {env_cfg.regime_noise}.")


def behaviour_statistics(action: torch.Tensor, next_obs: torch.Tensor) -> dict:
    """One episode's statistics (actions [T, 3], next observations [T, 11]): mean |a_t − a_{t−1}| and mean
    a² over steps and joints, mean |torso angle| and mean forward velocity."""
    change = (action[1:] - action[:-1]).abs().mean().item() if len(action) > 1 else 0.0
    return {"action_change": change, "energy": action.pow(2).mean().item(),
            "abs_angle": next_obs[:, ANGLE].abs().mean().item(), "x_vel": next_obs[:, X_VEL].mean().item()}


def statistic_steps(statistic: str, next_obs: torch.Tensor, action: torch.Tensor, prev_action: torch.Tensor) -> torch.Tensor:
    """Each step's share of a behaviour statistic (`behaviour_statistics`), shape [...]: its mean over an
    episode's steps is the statistic (|a_t − a_t−1| is 0 on an episode's first step, NaN `prev_action`)."""
    if statistic == "action_change":
        return torch.nan_to_num((action - prev_action).abs(), nan=0.0).mean(-1)
    if statistic == "energy":
        return action.pow(2).mean(-1)
    if statistic == "abs_angle":
        return next_obs[..., ANGLE].abs()
    if statistic == "x_vel":
        return next_obs[..., X_VEL]
    raise StyleshotError(f"Unknown behaviour statistic '{statistic}': expected one of {', '.join(LOWER_IS_MORE)}.")


class StatisticReward(Transform):
    """A constrained expert's reward keys: `env_reward` (Hopper's own) and `style_reward`, each step's share of
    `statistic`, signed so that more of the style is more reward (−|Δa| for smooth, +ẋ for speed); the loop
    mixes them with its multiplier (`stages.experts.ConstrainedExpert`)."""

    def __init__(self, statistic: str):
        super().__init__(in_keys=[], out_keys=[])
        statistic_steps(statistic, torch.zeros(1, 11), torch.zeros(1, 3), torch.zeros(1, 3))  # validate
        self.statistic, self.sign = statistic, -1.0 if LOWER_IS_MORE[statistic] else 1.0
        self._prev_action = None

    def _reset(self, tensordict, tensordict_reset):
        mask = tensordict.get("_reset", None) if tensordict is not None else None
        if self._prev_action is not None:
            self._prev_action = torch.full_like(self._prev_action, math.nan) if mask is None else \
                torch.where(mask.expand_as(self._prev_action), math.nan, self._prev_action)
        for key in ("env_reward", "style_reward"):
            tensordict_reset.set(key, torch.zeros(*tensordict_reset.batch_size, 1))
        return tensordict_reset

    def _step(self, tensordict, next_tensordict):
        action = tensordict["action"]
        prev = self._prev_action if self._prev_action is not None else torch.full_like(action, math.nan)
        share = statistic_steps(self.statistic, next_tensordict["observation"], action, prev).unsqueeze(-1)
        next_tensordict.set("env_reward", next_tensordict["reward"].clone())
        next_tensordict.set("style_reward", self.sign * share)
        self._prev_action = action.detach().clone()
        return next_tensordict

    def transform_observation_spec(self, observation_spec):
        for key in ("env_reward", "style_reward"):
            observation_spec[key] = Unbounded(shape=(*observation_spec.shape, 1), dtype=torch.float32,
                                              device=observation_spec.device)
        return observation_spec


def style_shaping(style: str, params: dict, next_obs: torch.Tensor, action: torch.Tensor,
                  prev_action: torch.Tensor) -> torch.Tensor:
    """The shaping term of `style` for a batch of steps, shape [..., 1]; NaN `prev_action` = no previous."""
    if style == "smooth":
        change = torch.nan_to_num(action - prev_action, nan=0.0)
        bonus = -params["weight"] * change.abs().pow(float(params.get("power", 2.0))).sum(-1)
    elif style == "energy":
        bonus = -params["weight"] * action.pow(2).sum(-1)
    elif style == "posture":
        upright = (1 - next_obs[..., ANGLE].abs() / params["angle_scale"]).clamp(min=0)
        bonus = params["angle_weight"] * upright - params["height_weight"] * (next_obs[..., Z] - params["target_height"]).abs()
    elif style == "speed":
        bonus = params["weight"] * next_obs[..., X_VEL]
    else:
        raise StyleshotError(f"Unknown Hopper style '{style}': expected one of smooth, energy, posture, speed.")
    return bonus.unsqueeze(-1)


class StyleShaping(Transform):
    """Adds one style's shaping term to `reward` and writes it as `shaping_reward` (expert training)."""

    def __init__(self, style: str, params: dict):
        super().__init__(in_keys=[], out_keys=[])
        style_shaping(style, params, torch.zeros(1, 11), torch.zeros(1, 3), torch.zeros(1, 3))  # validate
        self.style, self.params = style, dict(params)
        self._prev_action = None  # per env in the batch; NaN right after a reset

    def _reset(self, tensordict, tensordict_reset):
        mask = tensordict.get("_reset", None) if tensordict is not None else None
        if self._prev_action is not None:
            if mask is None:
                self._prev_action = torch.full_like(self._prev_action, math.nan)
            else:
                self._prev_action = torch.where(mask.expand_as(self._prev_action), math.nan, self._prev_action)
        tensordict_reset.set("shaping_reward", torch.zeros(*tensordict_reset.batch_size, 1))
        return tensordict_reset

    def _step(self, tensordict, next_tensordict):
        action = tensordict["action"]
        prev = self._prev_action if self._prev_action is not None else torch.full_like(action, math.nan)
        bonus = style_shaping(self.style, self.params, next_tensordict["observation"], action, prev)
        next_tensordict.set("shaping_reward", bonus)
        next_tensordict.set("reward", next_tensordict["reward"] + bonus)
        self._prev_action = action.detach().clone()
        return next_tensordict

    def transform_observation_spec(self, observation_spec):
        observation_spec["shaping_reward"] = Unbounded(shape=(*observation_spec.shape, 1), dtype=torch.float32,
                                                       device=observation_spec.device)
        return observation_spec


def shaping_params(env_cfg, shaping: str) -> dict:
    """The coefficients of style `shaping`'s expert reward (`env.shaping.STYLE`, its `gym_kwargs` aside), or one sentence."""
    if shaping not in env_cfg.shaping:
        raise StyleshotError(f"No shaping for style '{shaping}' in env.shaping: expected one of {', '.join(env_cfg.shaping)}.")
    return {k: v for k, v in dict(env_cfg.shaping[shaping]).items() if k not in ("gym_kwargs", "frames_scale")}


def expert_frames_scale(env_cfg, style: str) -> float:
    """`env.shaping.STYLE.frames_scale`: that expert's budget as a multiple of `profile.expert_frames` (1 if unset)."""
    return float(((env_cfg.get("shaping") or {}).get(style) or {}).get("frames_scale", 1.0))


def shaping_gym_kwargs(env_cfg, shaping: str) -> dict:
    """Hopper-v5's own arguments for style `shaping`'s expert env (`env.shaping.STYLE.gym_kwargs`), checked:
    each a `HopperEnv` argument, a healthy angle range inside v5's ±0.2 rad."""
    import inspect

    from gymnasium.envs.mujoco.hopper_v5 import HopperEnv
    from omegaconf import OmegaConf

    raw = (env_cfg.shaping.get(shaping) or {}).get("gym_kwargs") or {}
    kwargs = OmegaConf.to_container(raw) if OmegaConf.is_config(raw) else dict(raw)
    known = set(inspect.signature(HopperEnv.__init__).parameters) - {"self", "kwargs"}
    for key in kwargs:
        if key not in known:
            raise StyleshotError(f"env.shaping.{shaping}.gym_kwargs.{key} is not a Hopper-v5 argument: expected one of "
                                 f"{', '.join(sorted(known))}.")
    if "healthy_angle_range" in kwargs:
        low, high = kwargs["healthy_angle_range"]
        if not -0.2 <= low < high <= 0.2:
            raise StyleshotError(f"env.shaping.{shaping}.gym_kwargs.healthy_angle_range must be [low, high] with "
                                 f"-0.2 <= low < high <= 0.2 (inside v5's own termination), got [{low}, {high}].")
        kwargs["healthy_angle_range"] = (float(low), float(high))
    return kwargs


def gym_kwargs(env_cfg, shaping: str | None = None) -> dict:
    """gymnasium.make kwargs from the env config (episode limits are set by the profile); `shaping=STYLE`
    adds that expert's own (`shaping_gym_kwargs`)."""
    kwargs = dict(env_cfg.gym_kwargs or {})
    if shaping is not None:
        kwargs |= shaping_gym_kwargs(env_cfg, shaping)
    kwargs["terminate_when_unhealthy"] = bool(env_cfg.terminate_when_unhealthy)
    if env_cfg.max_episode_steps is not None:
        kwargs["max_episode_steps"] = int(env_cfg.max_episode_steps)
    return kwargs


def make_hopper_env(env_cfg, seed: int, num_envs: int | None = None, shaping: str | None = None,
                    style_reward: Transform | None = None):
    """A seeded TorchRL Hopper env; `num_envs > 1` batches through gymnasium's vector env.

    `shaping=STYLE` adds that style's reward term (`env.shaping.STYLE` coefficients) before the
    episode return is summed, for training the style's expert. `style_reward` (a
    `styleshot.reward.transform.StyleReward`) adds the discriminator's reward keys.
    """
    n = int(num_envs or env_cfg.num_envs)
    kwargs = gym_kwargs(env_cfg, shaping)
    base = GymEnv(env_cfg.gym_id, num_envs=n, **kwargs) if n > 1 else GymEnv(env_cfg.gym_id, **kwargs)
    transforms = [DoubleToFloat(), StepCounter()]
    if shaping is not None:
        transforms.append(StyleShaping(shaping, shaping_params(env_cfg, shaping)))
    if style_reward is not None:
        transforms.append(style_reward)
    env = TransformedEnv(base, Compose(*transforms, RewardSum()))
    env.set_seed(seed)
    return env


RECORDED = ("observation", "action", "next_observation", "reward", "terminated", "truncated")  # EpisodeBatch.play(record=True)
STACKED = ("observation", "action", "next_observation", "reward")


class EpisodeBatch:
    """`n` Hopper-v5 episodes played side by side, for evaluation: each step one batched actor call
    over the episodes still running; each env plays its first episode only. It stands in for a
    one-env TorchRL eval env in `algos.common.evaluate_policy` (the same float observations and
    `shaping=STYLE` reward as `make_hopper_env`'s transforms), at about a sixth of its cost a step.

    Env i is seeded as `make_env(seed=seed + i)` seeds its env, and plays the same episodes; later
    batches continue each env's own generator, so every evaluation plays fresh episodes.
    """

    def __init__(self, env_cfg, seed: int, n: int, shaping: str | None = None):
        import gymnasium as gym
        from torchrl.data import Bounded

        self.shaping = (shaping, shaping_params(env_cfg, shaping)) if shaping is not None else None
        kwargs = gym_kwargs(env_cfg, shaping)
        self.envs = [gym.make(env_cfg.gym_id, **kwargs) for _ in range(n)]
        for i, env in enumerate(self.envs):
            env.reset(seed=seed + i)  # as TorchRL's `set_seed` seeds a GymEnv: env i plays what make_env(seed + i) would
        space = self.envs[0].action_space
        self.action_spec_unbatched = Bounded(low=torch.as_tensor(space.low), high=torch.as_tensor(space.high),
                                             shape=space.shape, dtype=torch.float32)

    @torch.no_grad()
    def play(self, policy, max_steps: int, record: bool = False) -> list[dict]:
        """One episode per env, `policy` mapping observations [N, 11] to actions [N, 3] (e.g.
        `algos.common.action_sampler`): each episode's `return` and `length` (`record`: each step's
        `observation` and `next_observation` [T, 11], `action` [T, 3], `reward`, `terminated` and
        `truncated` [T] too)."""
        obs = torch.as_tensor(np.stack([env.reset()[0] for env in self.envs]), dtype=torch.float32)
        prev = torch.full((len(self.envs), 3), math.nan)
        episodes = [{"return": 0.0, "length": 0, **{key: [] for key in RECORDED}} for _ in self.envs]
        live = list(range(len(self.envs)))
        for _ in range(max_steps):
            action = policy(obs[live])
            next_obs, reward, ends = [], [], []
            for j, i in enumerate(live):
                o, r, terminated, truncated, _ = self.envs[i].step(action[j].numpy())
                next_obs.append(o)
                reward.append(r)
                ends.append((terminated, truncated))
            next_obs = torch.as_tensor(np.stack(next_obs), dtype=torch.float32)
            reward = torch.as_tensor(reward, dtype=torch.float32)
            if self.shaping is not None:
                reward = reward + style_shaping(*self.shaping, next_obs, action, prev[live]).squeeze(-1)
                prev[live] = action
            for j, i in enumerate(live):
                episode = episodes[i]
                episode["return"] += reward[j].item()
                episode["length"] += 1
                if record:
                    for key, value in zip(RECORDED, (obs[i].clone(), action[j], next_obs[j], reward[j], *ends[j])):
                        episode[key].append(value)
            obs[live] = next_obs
            live = [i for i, (terminated, truncated) in zip(live, ends) if not (terminated or truncated)]
            if not live:
                break
        for episode in episodes:
            for key in RECORDED:
                episode[key] = (torch.stack(episode[key]) if key in STACKED else torch.as_tensor(episode[key])) \
                    if record else None
        return episodes

    def close(self) -> None:
        for env in self.envs:
            env.close()


def max_episode_steps(env_cfg) -> int:
    """Steps in Hopper's longest episode: the profile's limit, or gymnasium's 1000."""
    return int(env_cfg.max_episode_steps) if env_cfg.max_episode_steps is not None else 1000
