"""stage=baseline baseline=bc at smoke, on the session's chain store: BCLoss fits, the clone is graded like a
fine-tune, one-shot BC clones one demo, and the Fig. 4 recipe is one `-m` away from its report."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from conftest import SMOKE, client_for, compose_cfg, run_cli, run_recipe_and_report, runs_by_stage, store_overrides
from styleshot.algos.bc import action_distance, action_nll, inside_bounds, train_bc
from styleshot.algos.registry import load_actor
from styleshot.data import read_dataset
from styleshot.envs import make_env
from styleshot.run import dispatch
from styleshot.stages import experts, pretrain
from styleshot.stages.baseline import expert_pairs

STYLES = ["smooth", "energy", "posture", "speed"]


def in_store(tmp, overrides):
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp)
        mp.setenv("STYLESHOT_LAUNCH_DIR", str(tmp))
        cfg = compose_cfg(["stage=baseline", "baseline=bc", *SMOKE, *store_overrides(tmp), *overrides])
        return cfg, dispatch(cfg)


@pytest.mark.long
def test_bc_loss_falls_and_the_clone_acts_like_the_held_out_expert(chain):
    """On the smoke chain's smooth expert: BCLoss (the NLL) falls, and on the val split's trajectories, which
    it never saw, the clone's mode moves toward the expert's actions and toward the expert policy's own mode."""
    tmp, cfg, _ = chain
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp)
        cfg = compose_cfg(["stage=baseline", "baseline=bc", *SMOKE, *store_overrides(tmp)])
        obs, act = expert_pairs(cfg, "smooth", "train")
        val = expert_pairs(cfg, "smooth", "val")
        expert = load_actor(experts.ensure(cfg, "smooth"), spec_of(cfg), "sac")
        spec = spec_of(cfg)
        actor = load_actor(pretrain.ensure(cfg, "policy.pt"), spec, "sac")
    assert len(obs) == 14 * cfg.profile.max_episode_steps  # 14 of the 20 smooth trajectories are train
    expert_mode = mode(expert, val[0])
    before = action_distance(actor, *val), (mode(actor, val[0]) - expert_mode).norm(dim=-1).mean(), action_nll(actor, *val, spec)
    fit = train_bc(actor, obs, act, spec, epochs=30, batch_size=64, lr=1e-3, min_updates=0, seed=0)
    assert fit["updates"] == 30 * -(-len(obs) // 64) and fit["epochs"] == 30
    assert fit["loss_last_epoch"] < fit["loss_first_epoch"] - 0.5
    after = action_distance(actor, *val), (mode(actor, val[0]) - expert_mode).norm(dim=-1).mean(), action_nll(actor, *val, spec)
    # measured: 0.62 -> 0.31 to the expert's sampled actions, 0.63 -> 0.04 to its mode, NLL 1.91 -> -0.88
    assert after[0] < 0.7 * before[0] and after[1] < 0.3 * before[1] and after[2] < before[2] - 1, (before, after)


def spec_of(cfg):
    env = make_env(cfg.env, seed=0, num_envs=1)
    spec = env.action_spec_unbatched
    env.close()
    return spec


def mode(actor, observations):
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        return actor(TensorDict({"observation": observations}, [len(observations)]))["action"]


def test_actions_on_the_bounds_are_moved_inside_them():
    from torchrl.data import Bounded

    spec = Bounded(-torch.ones(3), torch.ones(3), (3,))
    moved = inside_bounds(torch.tensor([[1.0, -1.0, 0.5]]), spec)
    assert (moved.abs() < 1).all() and moved[0, 2] == 0.5


@pytest.mark.long
def test_stage_baseline_clones_a_style_and_grades_it_like_a_fine_tune(chain):
    tmp = chain[0]
    cfg, result = in_store(tmp, ["style=smooth"])
    (run,) = [r for r in runs_by_stage(client_for(tmp))["baseline"] if r.data.params.get("style.name") == "smooth"]
    m = run.data.metrics
    for prefix in ("eval", "eval/deterministic", "eval/base", "eval/base/deterministic", "eval/reward_disc"):
        assert {f"{prefix}/style_cos", f"{prefix}/top1_accuracy"} <= set(m), prefix
    assert {"eval/return", "eval/base/return", "eval/deterministic/return"} <= set(m)
    assert m["bc/val_nll"] < m["bc/val_nll_before"] and m["bc/val_action_distance"] < m["bc/val_action_distance_before"]
    assert m["bc/loss_last_epoch"] < m["bc/loss_first_epoch"]
    assert m["bc/updates"] == cfg.baseline.epochs * -(-int(m["bc/pairs"]) // cfg.baseline.batch_size)
    assert run.data.params["baseline.name"] == "bc" and run.data.tags["styleshot.stage"] == "baseline"
    artifacts = {f.path for f in client_for(tmp).list_artifacts(run.info.run_id)}
    assert {"policy.pt", "media"} <= artifacts
    assert np.isclose(sum(m[f"target/{s}"] ** 2 for s in STYLES), 1.0)
    # The logged policy is the clone: stage=evaluate grades it to the same numbers on the same episodes.
    ecfg = compose_cfg(["stage=evaluate", *SMOKE, *store_overrides(tmp), "style=smooth",
                        f"evaluate.policy={result['policy']}"])
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp)
        graded = dispatch(ecfg)
    assert graded["eval/return"] == pytest.approx(m["eval/return"])
    assert graded["eval/style_cos"] == pytest.approx(m["eval/style_cos"])


@pytest.mark.long
def test_one_shot_bc_clones_the_one_demonstration_recorded_from_an_expert(chain, tmp_path):
    tmp = chain[0]
    demo = tmp_path / "smooth.h5"
    out = run_cli(["record", "--expert", "smooth", "--out", str(demo), "--seed", "1", *SMOKE, *store_overrides(tmp)],
                  cwd=tmp_path, module="styleshot.demo")
    assert out.returncode == 0, out.stderr[-2000:]
    (trajectory,) = read_dataset(demo, env="hopper").trajectories
    steps = len(trajectory)
    assert trajectory.style == "smooth" and steps == 60  # smoke: 60-step episodes
    cfg, result = in_store(tmp, ["style=demo", f"style.demo={demo}", "baseline.min_updates=50"])
    (run,) = [r for r in runs_by_stage(client_for(tmp))["baseline"] if r.data.params.get("style.name") == "demo"]
    m = run.data.metrics
    assert (m["bc/demonstrations"], m["bc/pairs"]) == (1.0, steps)
    assert m["bc/updates"] == m["bc/epochs"] == 50  # 60 pairs: one minibatch a pass, passes until min_updates
    assert m["bc/action_distance"] < m["bc/action_distance_before"]
    assert "demo/confidence" in m and "eval/style_cos" in m
    bad = run_cli(["record", "--expert", "selfish", "--out", str(tmp_path / "x.h5"), *SMOKE, *store_overrides(tmp)],
                  cwd=tmp_path, module="styleshot.demo")
    assert bad.returncode == 2 and bad.stderr.strip().splitlines() == [
        "error: --expert names a Hopper expert: one of smooth, energy, posture, speed with env=hopper, got --expert "
        "selfish with env=hopper."]
    assert not (tmp_path / "x.h5").exists()


@pytest.mark.long
def test_the_fig4_recipe_runs_both_methods_and_reports_the_paired_gains(chain):
    """`experiment=fig4_baselines -m` at smoke, cut to one style and two seeds: a fine-tune and a clone per
    seed, and the report's Fig. 4 table with Original RL, BC and the fine-tune and their paired gains."""
    tmp = chain[0]
    text = run_recipe_and_report("fig4_baselines", ["style=posture", "seed=42,56"], tmp, "fig4.md")
    section = text.split("### Fig. 4")[1]
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in section.splitlines() if line.startswith("| posture")]
    assert [r[1] for r in rows] == ["Original RL", "BC", "Fine-tune RL", "Fine-tune RL − BC", "Fine-tune RL − Original RL"]
    assert all(r[2] == "2" for r in rows[:3]) and all("(n=2)" in r[2] for r in rows[3:])
    assert rows[2][-1] == "2809.44 ± 404.78"  # the paper's Table 5 posture return
    assert (tmp / "fig4_returns.png").stat().st_size > 5_000 and (tmp / "fig4_cos.png").stat().st_size > 5_000


@pytest.mark.long
def test_the_gail_discriminator_scores_expert_pairs_above_the_bases_after_a_smoke_fit(chain):
    """GAILLoss's D, fitted as the fine-tune's warm-up fits it (expert train pairs against the base's own
    transitions), pays the expert's held-out pairs more than fresh base pairs it never saw."""
    from styleshot.reward.adversarial import GAILReward
    from styleshot.stages.collect import rollouts

    tmp, cfg, _ = chain
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp)
        cfg = compose_cfg(["stage=baseline", "baseline=gail", "style=smooth", *SMOKE, *store_overrides(tmp)])
        obs, act = expert_pairs(cfg, "smooth", "train")
        val = expert_pairs(cfg, "smooth", "val")
        base = pretrain.ensure(cfg, "policy.pt")
    pairs = lambda trajs: [torch.as_tensor(np.concatenate([getattr(t, k) for t in trajs])) for k in ("observations", "actions")]  # noqa: E731
    base_fit, base_fresh = pairs(rollouts(base, cfg.env, 10, 1, "base")), pairs(rollouts(base, cfg.env, 5, 100, "base"))  # fresh start states
    gail = GAILReward(obs, act, [1.0, 0, 0, 0], alpha=0.4, hidden_sizes=[64, 64], lr=1e-3, updates_per_batch=1,
                      warmup_updates=300, batch_size=128, grad_penalty=10.0, seed=0)
    done = torch.zeros(len(base_fit[0]), dtype=torch.bool)
    reward, observed = gail.relabel_sequence(*base_fit, done)
    assert observed is None and reward.shape == (len(done), 1) and ((reward >= 0) & (reward <= 0.4)).all()
    expert_p, base_p = gail.probability(*val).mean().item(), gail.probability(*base_fresh).mean().item()
    assert expert_p > base_p + 0.2, (expert_p, base_p)


@pytest.mark.long
def test_stage_baseline_gail_fine_tunes_on_alpha_times_d_and_is_graded_like_a_fine_tune(chain):
    from torchrl.objectives import SACLoss

    from conftest import recording_rewards

    tmp = chain[0]
    with recording_rewards(SACLoss) as consumed:
        cfg, result = in_store(tmp, ["baseline=gail", "style=speed"])
    (run,) = [r for r in runs_by_stage(client_for(tmp))["baseline"] if r.data.params.get("baseline.name") == "gail"]
    m = run.data.metrics
    assert {"eval/style_cos", "eval/base/style_cos", "eval/deterministic/return", "train/style_reward"} <= set(m)
    style = torch.cat([td["next", "style_reward"].flatten() for td in consumed])
    assert len(consumed) > 0 and ((style >= 0) & (style <= cfg.reward.alpha)).all() and style.std() > 0
    history = [h.value for h in client_for(tmp).get_metric_history(run.info.run_id, "train/style_reward")]
    assert len(history) == cfg.finetune.total_frames // cfg.finetune.frames_per_batch
