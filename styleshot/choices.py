"""The string-valued choices of the config, as Enums: the schemas reject any other value at compose time."""

from enum import StrEnum


class StyleKind(StrEnum):
    mix = "mix"          # mix_XXXX: binary digits over the env's styles
    named = "named"      # one style by name (0.95 / 0.05)
    vector = "vector"    # style.vector=[...]
    demo = "demo"        # style.demo=PATH: the mean ẑ of one demonstration
    random = "random"    # one of the 200 unseen vectors (paper §4.4)


class RewardKind(StrEnum):
    cos2 = "cos2"          # α · cos(ẑ, z)²
    distance = "distance"  # 1 − ‖ẑ − z‖ / √d (Alg. 3)


class Scoring(StrEnum):
    batch = "batch"  # one discriminator call per collected batch
    step = "step"    # one call per env step


class Exploration(StrEnum):
    random = "random"                # sampled actions, as the experts' dataset was collected
    deterministic = "deterministic"  # the policy's mode


class ActionRegime(StrEnum):
    """How a Hopper rollout that is collected or graded for style samples its actions (the sampled view)."""
    policy = "policy"          # the policy's own draws (the paper's): a policy's entropy is in its windows
    mode_noise = "mode_noise"  # its mode plus i.i.d. Gaussian noise of env.regime_noise, the same for every policy
