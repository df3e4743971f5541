"""Environments: Hopper-v5 (MuJoCo, gymnasium) now; Overcooked (PettingZoo) in its own issue."""

from styleshot.envs.hopper import make_hopper_env


def make_env(env_cfg, seed: int, num_envs: int | None = None, shaping: str | None = None, style_reward=None):
    """Build the TorchRL env named by `env_cfg.name`, seeded (`shaping`: a style's expert reward;
    `style_reward`: a `StyleReward` transform for fine-tuning)."""
    if env_cfg.name == "hopper":
        return make_hopper_env(env_cfg, seed=seed, num_envs=num_envs, shaping=shaping, style_reward=style_reward)
    from styleshot import StyleshotError

    raise StyleshotError(f"Unknown env '{env_cfg.name}': expected hopper.")
