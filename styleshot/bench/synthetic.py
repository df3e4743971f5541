"""Synthetic style windows and a discriminator fitted on them: the inputs of the discriminator and reward benchmarks."""

from __future__ import annotations


def style_windows(n: int, features: int, classes: int = 4, separation: float = 6.0, seed: int = 0):
    """Synthetic standardised windows (float32 X [n, features], labels y): `classes` Gaussian clusters
    of unit noise whose means lie `separation` noise stds apart on average (6: clusters overlap a
    little, a pairwise Bayes error near 0.1%)."""
    import numpy as np

    rng = np.random.default_rng(seed)
    means = rng.normal(size=(classes, features))
    means *= separation / np.linalg.norm(means[:, None] - means[None], axis=-1)[np.triu_indices(classes, 1)].mean()
    y = rng.integers(classes, size=n)
    X = means[y] + rng.normal(size=(n, features))
    return ((X - X.mean(0)) / X.std(0)).astype(np.float32), y


def discriminator_windows(cfg, windows, separation):
    """Hopper-width `style_windows` and a maker of unfitted `cfg.discriminator` estimators."""
    from styleshot.discriminator import make_discriminator
    from styleshot.features import HOPPER_FEATURE_NAMES

    def make():
        return make_discriminator(cfg.discriminator.name, random_state=0, **dict(cfg.discriminator.params))

    return (*style_windows(windows, len(HOPPER_FEATURE_NAMES), separation=separation), make)


def synthetic_style_model(cfg, windows: int = 8000):
    """A `StyleDiscriminator` of `cfg.discriminator` fitted on `style_windows`, whose standardiser is
    fitted on real Hopper windows of a random policy: the reward path's full cost on real input."""
    from threadpoolctl import threadpool_limits

    from styleshot.discriminator.model import StyleDiscriminator, window_features
    from styleshot.envs import make_env
    from styleshot.features import Standardizer, sliding_windows

    X, y, make = discriminator_windows(cfg, windows, separation=6.0)
    with threadpool_limits(cfg.threads or None):
        est = make().fit(X, y)
    env = make_env(cfg.env, seed=0, num_envs=1)
    td = env.rollout(400, break_when_any_done=False)
    env.close()
    L = cfg.reward.window
    feats = window_features("hopper", sliding_windows(td["observation"], L), sliding_windows(td["action"], L))
    return StyleDiscriminator(est, Standardizer().fit(feats), "hopper", list(cfg.env.styles), L, cfg.discriminator.name)
