"""The Hopper action regime (`env.action_regime`): how a rollout collected or graded for style samples its
actions. `mode_noise` acts at the policy's mode plus one fixed noise, whatever the policy's own entropy."""

from __future__ import annotations

import pytest
import torch
from tensordict.nn import TensorDictModule
from torchrl.envs.utils import ExplorationType, set_exploration_type

from conftest import SMOKE, compose_cfg
from styleshot.algos.common import ModeNoiseSampler, action_sampler, regime_noise, regime_policy
from styleshot.algos.sac import make_collection_policy, make_sac_actor
from styleshot.envs import make_env
from styleshot.grading import rollout_windows


def wide_actor(seed: int = 0):
    """A fresh SAC actor whose own draws are wide (its scale pushed up): its entropy is what `policy` reads."""
    cfg = compose_cfg(SMOKE)
    env = make_env(cfg.env, seed=0)
    torch.manual_seed(seed)
    actor = make_sac_actor(11, env.action_spec_unbatched, [32, 32])
    with torch.no_grad():
        last = actor.module[0].module[0][-1]  # the MLP's output layer: (loc, scale-before-softplus)
        last.bias[3:] += 2.0
        last.weight.mul_(0.2)  # a calm mode
    return actor, env


def test_mode_noise_is_the_mode_plus_its_own_fixed_noise_whatever_the_policys_entropy():
    actor, env = wide_actor()
    obs = env.reset()["observation"].expand(20_000, -1)
    torch.manual_seed(0)
    mode = action_sampler(actor, mode=True)(obs)
    noisy = action_sampler(actor, noise=0.05)(obs)
    own = action_sampler(actor)(obs)
    assert isinstance(action_sampler(actor, noise=0.05), ModeNoiseSampler)
    assert (noisy - mode).mean(0).abs().max() < 0.002 and (noisy - mode).std(0).sub(0.05).abs().max() < 0.002
    assert (own - mode).std(0).min() > 0.3  # the policy's own draws: its entropy, six times the regime's noise
    assert noisy.abs().max() <= 1
    edge = ModeNoiseSampler(lambda o: (torch.full((len(o), 3), 20.0), torch.ones(len(o), 3)), -torch.ones(3),
                            torch.ones(3), 0.5)(obs[:100])
    assert edge.max() == 1 and 0.4 < (edge == 1).float().mean() < 0.6  # a mode at the bound: half the draws clipped


def test_regime_policy_acts_with_the_mode_or_the_regime():
    actor, _ = wide_actor()
    cfg = compose_cfg([*SMOKE, "env.action_regime=mode_noise", "env.regime_noise=0.1"])
    assert regime_noise(cfg.env) == 0.1 and regime_noise(compose_cfg(SMOKE).env) is None
    assert regime_policy(actor, cfg.env, "deterministic") is actor  # the mode view is the mode
    assert regime_policy(actor, compose_cfg(SMOKE).env, "random") is actor  # policy: its own draws
    policy = regime_policy(actor, cfg.env, "random")
    assert isinstance(policy, TensorDictModule) and policy.module.noise == 0.1
    assert make_collection_policy(actor, 0.1).module.noise == 0.1
    assert not isinstance(make_collection_policy(actor).module, ModeNoiseSampler)


def test_under_mode_noise_the_sampled_view_reads_as_the_mode_does():
    """The graded statistics: under `policy` a wide policy's sampled action change is many times its mode's;
    under `mode_noise` it is its mode's plus the noise's own share; the mode view is the same in both."""
    actor, _ = wide_actor()
    views = {}
    for regime in ("policy", "mode_noise"):
        cfg = compose_cfg([*SMOKE, f"env.action_regime={regime}"])
        for exploration in ("random", "deterministic"):
            with set_exploration_type(ExplorationType.RANDOM):
                _, obs, act, stats = rollout_windows(actor, cfg.env, 2, seed=3, window=cfg.reward.window,
                                                     exploration=exploration)
            views[regime, exploration] = stats["action_change"]
    assert views["policy", "deterministic"] == pytest.approx(views["mode_noise", "deterministic"])
    mode = views["policy", "deterministic"]
    noise_share = 0.05 * 2 ** 0.5 * (2 / torch.pi) ** 0.5  # E|ε_t - ε_t-1| of the regime's noise
    assert views["mode_noise", "random"] == pytest.approx(mode + noise_share, abs=0.5 * noise_share)
    assert views["policy", "random"] > 4 * views["mode_noise", "random"]
