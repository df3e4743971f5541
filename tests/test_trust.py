"""finetune.start_kl (styleshot.algos.trust): the KL to the starting actor holds a SAC fine-tune's actor near it."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from styleshot.algos.sac import make_sac, sac_update
from styleshot.algos.trust import StartTrustRegion
from styleshot.envs import make_env

from conftest import compose_cfg


def kl_to(start, actor, states) -> float:
    """Mean KL(start ‖ actor) of the two actors' Gaussians over `states`."""
    with torch.no_grad():
        a, b = (net.get_dist(TensorDict({"observation": states}, [len(states)])) for net in (start, actor))
        return (b.scale.log() - a.scale.log() + (a.scale ** 2 + (a.loc - b.loc) ** 2) / (2 * b.scale ** 2) - 0.5
                ).sum(-1).mean().item()


def train(weight: float, updates: int = 150):
    """`updates` SAC steps at a high actor rate (1e-3) on seeded random Hopper transitions, with the KL term at
    `weight` (0: none); (the starting actor, the trained one, the states, the trust region)."""
    torch.manual_seed(0)
    cfg = compose_cfg(["profile=smoke", "algo.optim.actor_lr=1e-3"])
    env = make_env(cfg.env, seed=0)
    actor, loss, target_updater, optim, buffer = make_sac(cfg.algo, env)
    data = env.rollout(1000, break_when_any_done=False)  # random actions (no policy), resets inside
    buffer.extend(data.reshape(-1))
    start = StartTrustRegion(actor, weight).start
    trust = StartTrustRegion(actor, weight) if weight else None
    for _ in range(updates):
        sac_update(loss, optim, target_updater, buffer.sample(), trust=trust)
    return start, actor, data["observation"], trust


def test_the_kl_term_holds_the_actor_near_its_start_and_is_logged():
    start, free, states, _ = train(0.0)
    _, held, _, trust = train(10.0)
    free_kl, held_kl = kl_to(start, free, states), kl_to(start, held, states)
    assert free_kl > 0.01  # the free actor moved
    assert held_kl < 0.25 * free_kl, (held_kl, free_kl)
    logged = trust.metrics()["train/start_kl"]
    assert 0 < logged < free_kl and trust.metrics() == {}  # the mean since the last call, then reset


def test_a_resumed_trust_region_keeps_the_weights_it_first_started_from():
    start, moved, states, trust = train(1.0, updates=20)
    resumed = StartTrustRegion(moved, 1.0)  # a resumed run's actor is the moved one...
    assert kl_to(resumed.start, moved, states) == pytest.approx(0.0, abs=1e-9)
    resumed.load_state_dict(trust.state_dict())  # ...and the checkpoint gives back the start
    assert kl_to(resumed.start, start, states) == pytest.approx(0.0, abs=1e-9)
    assert not any(p.requires_grad for p in resumed.start.parameters())
