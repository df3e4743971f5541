"""Environments: Hopper-v5 (MuJoCo, gymnasium), Overcooked (PettingZoo over the `overcooked` package)
and the point of the style reward's learnability test."""

from styleshot.envs import hopper
from styleshot.envs.hopper import make_hopper_env


def make_env(env_cfg, seed: int, num_envs: int | None = None, shaping: str | None = None, style_reward=None):
    """Build the TorchRL env named by `env_cfg.name`, seeded (`shaping`: a style's expert reward;
    `style_reward`: a `StyleReward` transform for fine-tuning)."""
    from styleshot import StyleshotError

    if env_cfg.name == "hopper":
        return make_hopper_env(env_cfg, seed=seed, num_envs=num_envs, shaping=shaping, style_reward=style_reward)
    if env_cfg.name == "overcooked":
        from styleshot.envs.overcooked import make_overcooked_torchrl

        if shaping is not None:
            raise StyleshotError("env=overcooked has no expert shaping.")
        games = env_cfg.num_envs if num_envs is None else num_envs  # games stepped in lockstep
        env = make_overcooked_torchrl(seed=seed, num_envs=games, layout=env_cfg.layout, horizon=env_cfg.horizon,
                                      shaping_factor=env_cfg.shaping_factor, observation=env_cfg.observation)
        if style_reward is not None:
            env.append_transform(style_reward)
        return env
    if env_cfg.name == "point":
        from styleshot.envs.point import make_point_env

        if shaping is not None:
            raise StyleshotError("env=point has no expert shaping: its styles are scripted.")
        return make_point_env(env_cfg, seed=seed, style_reward=style_reward)
    raise StyleshotError(f"Unknown env '{env_cfg.name}': expected hopper, overcooked or point.")


def make_eval_env(env_cfg, seed: int, episodes: int, shaping: str | None = None):
    """An env for `algos.common.evaluate_policy`: on Hopper, `episodes` episodes played side by side
    (`hopper.EpisodeBatch`); elsewhere one TorchRL env playing them in turn."""
    if env_cfg.name == "hopper":
        from styleshot.envs.hopper import EpisodeBatch

        return EpisodeBatch(env_cfg, seed=seed, n=episodes, shaping=shaping)
    return make_env(env_cfg, seed=seed, num_envs=1, shaping=shaping)


def max_episode_steps(env_cfg) -> int:
    """Steps in the env's longest episode (Hopper: its episode limit; Overcooked: its horizon)."""
    if env_cfg.name == "overcooked":
        from styleshot.envs.overcooked import max_episode_steps as overcooked_steps

        return overcooked_steps(env_cfg)
    if env_cfg.name == "point":
        return int(env_cfg.episode_steps)
    return hopper.max_episode_steps(env_cfg)
