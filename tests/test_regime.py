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
    own = compose_cfg([*SMOKE, "env.action_regime=policy"])
    assert regime_noise(cfg.env) == 0.1 and regime_noise(own.env) is None
    assert compose_cfg(SMOKE).env.action_regime == "mode_noise"  # the default
    assert regime_policy(actor, cfg.env, "deterministic") is actor  # the mode view is the mode
    assert regime_policy(actor, own.env, "random") is actor  # policy: its own draws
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


def test_the_style_checks_verdicts_take_each_experts_worse_view_and_the_bases_top_style_per_view():
    from styleshot.stages.style_check import verdicts

    styles = ["smooth", "energy"]
    shares = {("smooth", "sampled"): {"smooth": 0.9, "energy": 0.1}, ("smooth", "mode"): {"smooth": 0.79, "energy": 0.21},
              ("energy", "sampled"): {"smooth": 0.1, "energy": 0.9}, ("energy", "mode"): {"smooth": 0.0, "energy": 1.0},
              ("base", "sampled"): {"smooth": 0.6, "energy": 0.4}, ("base", "mode"): {"smooth": 0.3, "energy": 0.7}}
    verdict = verdicts(shares, styles)
    assert verdict["named"] == {"smooth": 0.79, "energy": 0.9}
    assert not verdict["experts_named"] and not verdict["base_agrees"]
    assert verdict["base_top"] == {"sampled": "smooth", "mode": "energy"}
    shares[("smooth", "mode")] = {"smooth": 0.8, "energy": 0.2}
    shares[("base", "mode")] = {"smooth": 0.5, "energy": 0.5}  # a tie reads as the first style
    verdict = verdicts(shares, styles)
    assert verdict["experts_named"] and verdict["base_agrees"]


@pytest.mark.long
def test_stage_style_check_reads_every_expert_and_the_base_in_both_views_with_the_grader(chain):
    """`stage=style_check` on the chain: 5 policies x 2 views, each row the shares of its windows read as
    each style (summing to 1), logged with the two checks, beside each view's behaviour statistics."""
    from conftest import client_for, store_overrides
    from styleshot.run import dispatch

    tmp = chain[0]
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp)
        out = dispatch(compose_cfg(["stage=style_check", *SMOKE, *store_overrides(tmp)]))
    styles = ["smooth", "energy", "posture", "speed"]
    assert set(out["shares"]) == {(p, v) for p in ["base", *styles] for v in ("sampled", "mode")}
    assert all(sum(row.values()) == pytest.approx(1.0) for row in out["shares"].values())
    (run,) = [r for r in client_for(tmp).search_runs([e.experiment_id for e in client_for(tmp).search_experiments()])
              if r.data.tags.get("styleshot.stage") == "style_check"]
    m = run.data.metrics
    for (policy, view), row in out["shares"].items():
        assert all(m[f"check/{policy}/{view}/read_as_{s}"] == pytest.approx(v) for s, v in row.items())
        assert f"check/{policy}/{view}/stats/action_change" in m
    assert m["check/experts_named"] == float(out["experts_named"])
    assert m["check/base_agrees"] == float(out["base_agrees"])
    assert all(m[f"check/{s}/named"] == pytest.approx(min(out["shares"][s, v][s] for v in ("sampled", "mode"))) for s in styles)
    assert run.data.tags["styleshot.check.base_top.mode"] == out["base_top"]["mode"]
