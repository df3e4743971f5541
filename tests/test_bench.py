"""The benchmark harness: median of interleaved trials, ratio = value / baseline, JSON lines."""

from __future__ import annotations

import itertools
import json

import pytest

from conftest import run_cli
from styleshot.bench import interleaved
from styleshot.bench.overcooked_env import bench_overcooked_env
from styleshot.bench.reward_overhead import bench_reward_overhead
from styleshot.bench.sac_update import bench_sac_update
from styleshot.config import compose


def test_interleaved_reports_medians_and_their_ratio():
    ours, base = itertools.cycle([10.0, 30.0, 20.0]), itertools.cycle([5.0, 100.0, 10.0])
    out = interleaved("x", lambda: next(ours), lambda: next(base), trials=3, unit="u")
    assert (out["value"], out["baseline"], out["ratio"]) == (20.0, 10.0, 2.0)


def test_sac_update_bench_times_both_updates(tmp_path):
    cfg = compose(["profile=smoke"])
    out = bench_sac_update(cfg, trials=3, updates=5, fill=300)
    assert out["name"] == "sac_update" and out["value"] > 0 and out["baseline"] > 0
    assert out["ratio"] == pytest.approx(out["value"] / out["baseline"], rel=1e-2)


def test_cli_prints_one_json_line_and_rejects_too_few_trials(tmp_path):
    bad = run_cli(["collector", "--trials", "2"], cwd=tmp_path, module="styleshot.bench")
    assert bad.returncode == 2 and "--trials must be at least 3" in bad.stderr
    out = run_cli(["collector", "--trials", "3", "profile=smoke", "algo.frames_per_batch=50"], cwd=tmp_path,
                  module="styleshot.bench")
    assert out.returncode == 0, out.stderr
    (line,) = [l for l in out.stdout.splitlines() if l.startswith("{")]
    row = json.loads(line)
    assert set(row) >= {"name", "value", "baseline", "ratio"} and row["name"] == "collector"
    assert row["frames_per_batch"] == 50 and 0 < row["ratio"] < 10


@pytest.mark.parametrize("scoring", ["batch", "step"])
def test_reward_overhead_scores_windows_and_reports_its_ratio(scoring):
    cfg = compose(["profile=smoke", f"reward.scoring={scoring}"])
    out = bench_reward_overhead(cfg, trials=3, frames=120, windows=400)
    assert out["name"] == "reward_overhead" and out["scoring"] == scoring and out["frames_per_batch"] == 20
    assert out["ratio"] == pytest.approx(out["value"] / out["baseline"], rel=1e-2)
    assert out["scored_fraction"] > 0.3  # windows filled, so the styled collector really scored them


def test_overcooked_env_bench_times_the_wrapped_env_against_the_raw_game():
    out = bench_overcooked_env(compose(["profile=smoke"]), trials=3, steps=300)
    assert out["name"] == "overcooked_env" and out["layout"] == "cramped_room" and out["horizon"] == 400
    assert out["games_per_env"] == 8  # the smoke profile's team count: the benchmark times what training steps
    assert out["ratio"] == pytest.approx(out["value"] / out["baseline"], rel=1e-2)
    assert 0 < out["ratio"] < 1.5  # the wrapped env does the raw game's work and more


def test_the_package_registers_every_bench_and_re_exports_compose():
    import styleshot.bench as bench
    import styleshot.config

    assert set(bench.BENCHES) == {"sac_update", "collector", "discriminator_infer", "discriminator_fit",
                                  "reward_overhead", "rollout", "overcooked_env"}
    assert bench.compose is styleshot.config.compose and bench.BENCHES["sac_update"] is bench_sac_update


def test_the_baselines_do_the_same_work_as_styleshot():
    """The CleanRL-form baselines run networks of the same shapes, and draw actions in the same form."""
    import torch

    from styleshot.algos.sac import make_collection_policy, make_sac
    from styleshot.bench.cleanrl import CleanRLActor, CleanRLSoftQ, cleanrl_sample
    from styleshot.envs import make_env

    cfg = compose(["profile=smoke"])
    env = make_env(cfg.env, seed=0)
    actor, loss, *_ = make_sac(cfg.algo, env)
    spec = actor.spec["action"]
    hidden = cfg.algo.hidden_sizes[0]
    sizes = lambda params: sorted(p.numel() for p in params)  # noqa: E731
    ours_actor = sizes(loss.actor_network_params.values(True, True))
    theirs = CleanRLActor(11, 3, hidden, spec.space.low, spec.space.high)
    # CleanRL's two heads (mean, log std) are one layer of twice the width in ours.
    heads = [theirs.fc_mean.weight.numel() + theirs.fc_logstd.weight.numel(), theirs.fc_mean.bias.numel() * 2]
    assert ours_actor == sorted([p.numel() for p in (*theirs.fc1.parameters(), *theirs.fc2.parameters())] + heads)
    q = CleanRLSoftQ(11, 3, hidden)
    # SACLoss stacks its two critics' weights (one vmapped network): each tensor holds both.
    assert sizes(loss.qvalue_network_params.values(True, True)) == [2 * n for n in sizes(q.parameters())]
    # The collector's sampler and the plain loop's draw the same actions from the same network and seed.
    obs = env.reset()["observation"].expand(64, -1)
    torch.manual_seed(3)
    ours = make_collection_policy(actor).module(obs)
    torch.manual_seed(3)
    plain = cleanrl_sample(*actor.module[0].module(obs), spec.space.low, spec.space.high)
    assert torch.allclose(ours, plain, atol=1e-6)
