"""Hopper evaluation episodes played side by side (`envs.hopper.EpisodeBatch`): the same episodes, actions
and shaped returns as TorchRL's one-env rollout, in fewer µs a step (`python -m styleshot.bench rollout`)."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from conftest import SMOKE, compose_cfg
from styleshot.algos.common import action_sampler, evaluate_policy
from styleshot.algos.sac import make_sac_actor
from styleshot.envs import make_env, make_eval_env
from styleshot.envs.hopper import EpisodeBatch

STEPS = 60


def fresh_actor(env, seed: int = 0):
    torch.manual_seed(seed)
    return make_sac_actor(11, env.action_spec_unbatched, [32, 32])


@pytest.mark.parametrize("mode", [True, False])
def test_the_action_sampler_acts_as_the_actor_does(mode):
    """Its mode is the actor's deterministic action and its draws the actor's own, bit for bit."""
    cfg = compose_cfg(SMOKE)
    env = make_env(cfg.env, seed=0)
    actor = fresh_actor(env)
    td = env.rollout(20, break_when_any_done=False)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC if mode else ExplorationType.RANDOM):
        torch.manual_seed(3)
        expected = actor(td.clone())["action"]
        torch.manual_seed(3)
        got = action_sampler(actor, mode=mode)(td["observation"])
    assert torch.equal(got, expected)
    assert (got.std(0) > 0.01).all()  # actions that vary with the state


@pytest.mark.parametrize("shaping", [None, "smooth", "posture"])
def test_a_batch_plays_the_episodes_make_env_would(shaping):
    """Env i of a batch seeded s plays make_env(seed=s + i)'s first episode: the same length and the
    same (shaped) return, in the mode."""
    cfg = compose_cfg(SMOKE)
    batch = make_eval_env(cfg.env, seed=5, episodes=3, shaping=shaping)
    assert isinstance(batch, EpisodeBatch)
    actor = fresh_actor(batch, seed=1)
    played = batch.play(action_sampler(actor, mode=True), STEPS, record=True)
    for i, episode in enumerate(played):
        one = make_env(cfg.env, seed=5 + i, num_envs=1, shaping=shaping)
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            td = one.rollout(STEPS, actor, break_when_any_done=True)
        assert episode["length"] == td.shape[0]
        assert episode["return"] == pytest.approx(td["next", "reward"].sum().item(), rel=1e-5)
        assert torch.allclose(episode["action"], td["action"], atol=1e-5)
        # The same to float rounding (a batched matmul rounds unlike a one-row one)
        assert torch.allclose(episode["next_observation"], td["next", "observation"], atol=1e-5)
    assert len({round(e["return"], 4) for e in played}) == 3  # three different episodes


def test_evaluate_policy_plays_fresh_episodes_in_batches_of_the_batchs_size():
    """Five episodes on a batch of two: three batches, every episode its own; the mean and lengths
    are those of the episodes played."""
    cfg = compose_cfg(SMOKE)
    batch = make_eval_env(cfg.env, seed=0, episodes=2)
    actor = fresh_actor(batch)
    policy = action_sampler(actor, mode=True)
    rounds = [batch.play(policy, STEPS) for _ in range(3)]
    expected = [e["return"] for r in rounds for e in r][:5]
    again = make_eval_env(cfg.env, seed=0, episodes=2)
    metrics = evaluate_policy(actor, again, 5, STEPS)
    assert metrics["eval/return"] == pytest.approx(sum(expected) / 5)
    assert len({round(r, 4) for r in expected}) == 5
    assert metrics["eval/episode_length"] <= STEPS


def test_rollout_bench_times_the_batch_against_a_plain_vector_loop():
    from styleshot.bench.rollout import bench_rollout

    cfg = compose_cfg([*SMOKE, "profile.eval_episodes=2", "env.max_episode_steps=50"])
    out = bench_rollout(cfg, trials=3)
    assert out["name"] == "rollout" and out["episodes"] == 2 and out["episode_steps"] == 50
    assert out["value"] > 0 and out["baseline"] > 0
    assert out["ratio"] == pytest.approx(out["value"] / out["baseline"], rel=1e-2)


def test_a_recorded_episode_is_a_trajectory_step_by_step():
    """record=True: each step's observation is the last step's next observation, the rewards sum to the
    return, and only the last step ends the episode (terminated, or truncated at the env's limit)."""
    cfg = compose_cfg([*SMOKE, "env.terminate_when_unhealthy=true", "env.max_episode_steps=200"])
    batch = make_eval_env(cfg.env, seed=2, episodes=3)
    torch.manual_seed(0)
    played = batch.play(action_sampler(fresh_actor(batch)), 500, record=True)
    for episode in played:
        length = episode["length"]
        assert episode["observation"].shape == (length, 11) and episode["action"].shape == (length, 3)
        assert torch.equal(episode["observation"][1:], episode["next_observation"][:-1])
        assert episode["reward"].sum().item() == pytest.approx(episode["return"], rel=1e-5)
        ends = episode["terminated"] | episode["truncated"]
        assert ends[-1] and not ends[:-1].any()
    assert any(e["terminated"][-1] for e in played)  # a fresh actor falls before the 200-step limit
