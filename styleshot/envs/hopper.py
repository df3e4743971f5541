"""Hopper-v5 through TorchRL's GymEnv, with the transforms SAC and PPO need.

obs[0] is the torso height, obs[1] the torso angle, obs[5] the forward velocity; actions are 3-d
torques in [-1, 1]. Style shapings (smooth, energy, posture, speed) come with the experts stage.
"""

from __future__ import annotations

from torchrl.envs import Compose, DoubleToFloat, GymEnv, RewardSum, StepCounter, TransformedEnv


def gym_kwargs(env_cfg) -> dict:
    """gymnasium.make kwargs from the env config (episode limits are set by the profile)."""
    kwargs = dict(env_cfg.gym_kwargs or {})
    kwargs["terminate_when_unhealthy"] = bool(env_cfg.terminate_when_unhealthy)
    if env_cfg.max_episode_steps is not None:
        kwargs["max_episode_steps"] = int(env_cfg.max_episode_steps)
    return kwargs


def make_hopper_env(env_cfg, seed: int, num_envs: int | None = None):
    """A seeded TorchRL Hopper env; `num_envs > 1` batches through gymnasium's vector env."""
    n = int(num_envs or env_cfg.num_envs)
    kwargs = gym_kwargs(env_cfg)
    base = GymEnv(env_cfg.gym_id, num_envs=n, **kwargs) if n > 1 else GymEnv(env_cfg.gym_id, **kwargs)
    env = TransformedEnv(base, Compose(DoubleToFloat(), StepCounter(), RewardSum()))
    env.set_seed(seed)
    return env


def max_episode_steps(env_cfg) -> int:
    return int(env_cfg.max_episode_steps) if env_cfg.max_episode_steps is not None else 1000
