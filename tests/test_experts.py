"""Stage `experts` at smoke: four shaped fine-tunes of one base policy, found again by content key."""

from __future__ import annotations

import math

import pytest
import torch
from omegaconf import OmegaConf

from conftest import SMOKE, all_runs, client_for, compose_cfg, store_overrides
from styleshot.run import dispatch
from styleshot.stages import experts, pretrain

STYLES = ["smooth", "energy", "posture", "speed"]
STATS = ["return", "action_change", "energy", "abs_angle", "height", "x_vel"]
VIEWS = ["sampled", "mode"]


def test_experts_are_warm_started_fine_tunes_reused_by_key(in_tmp):
    cfg = compose_cfg(["stage=experts", *SMOKE, "profile.expert_frames=200", *store_overrides(in_tmp)])
    results = dispatch(cfg)
    client = client_for(in_tmp)
    runs = all_runs(client)
    stages = sorted(r.data.tags["styleshot.stage"] for r in runs)
    assert stages == ["experts"] * 5 + ["pretrain"]  # base, 4 experts, this job
    (job,) = [r for r in runs if "styleshot.content_key" not in r.data.tags]
    for name in [*STYLES, "base"]:
        for view in VIEWS:
            for stat in STATS:
                assert job.data.metrics[f"expert/{name}/{view}/{stat}"] == results[name][view][stat]
        assert results[name]["sampled"]["action_change"] != results[name]["mode"]["action_change"]
    for style in STYLES:  # each expert's own statistic over the base's, per view
        stat = cfg.env.statistics[style]
        for view in VIEWS:
            assert job.data.metrics[f"expert/{style}/{view}/ratio"] == results[style][view][stat] / results["base"][view][stat]
    assert job.data.metrics["expert/owned"] == sum(results[s]["owns"] for s in STYLES)
    keys = {experts.content_key(cfg, s) for s in STYLES}
    assert len(keys) == 4 and pretrain.content_key(pretrain.prerequisite_cfg(cfg), 42) not in keys
    # Each expert starts from the base policy and moves away from it.
    base = torch.load(pretrain.ensure(cfg), weights_only=True)["actor"]
    for style in STYLES:
        expert = torch.load(experts.ensure(cfg, style), weights_only=True)["actor"]
        assert all(expert[k].shape == v.shape for k, v in base.items())
        assert any(not torch.equal(expert[k], v) for k, v in base.items()), style
    assert len(all_runs(client)) == 6  # the calls above reused everything
    dispatch(cfg)
    assert len(all_runs(client)) == 7  # a second job: one new run, no retraining


def test_a_styles_frames_scale_multiplies_its_experts_budget_and_enters_its_key_alone():
    """env.shaping.posture.frames_scale (2 by default): the posture expert trains twice profile.expert_frames, the
    others the profile's; changing it changes the posture expert's content key and no other's."""
    cfg = compose_cfg(SMOKE)
    frames = {s: experts.expert_cfg(cfg, s).algo.total_frames for s in cfg.env.styles}
    assert frames == {"smooth": 1000, "energy": 1000, "posture": 2000, "speed": 1000}
    keys = {s: experts.content_key(cfg, s) for s in cfg.env.styles}
    other = compose_cfg([*SMOKE, "env.shaping.posture.frames_scale=3"])
    assert experts.expert_cfg(other, "posture").algo.total_frames == 3000
    assert [s for s in cfg.env.styles if experts.content_key(other, s) != keys[s]] == ["posture"]


def test_an_expert_owns_its_style_only_by_the_margins_in_both_views():
    """Owning a style: the best of the four on its statistic, 25 % better than the base, at 0.3 x its
    return or more, sampled and in the mode."""
    env = compose_cfg(SMOKE).env
    row = lambda **kw: {"return": 100.0, "action_change": 1.0, "energy": 1.0, "abs_angle": 0.1, "height": 1.2,  # noqa: E731
                        "x_vel": 1.0, **kw}
    both = lambda **kw: {"sampled": row(**kw), "mode": row(**kw)}  # noqa: E731
    results = {"smooth": both(action_change=0.5), "energy": both(energy=0.7), "posture": both(abs_angle=0.07),
               "speed": both(x_vel=1.3, **{"return": 35.0}), "base": both(**{"return": 100.0})}
    owns = {s: experts.owns_its_style(results, s, env) for s in STYLES}
    assert all(o["owns"] == 1.0 for o in owns.values())
    assert owns["smooth"]["mode/ratio"] == 0.5 and owns["speed"]["sampled/return_ratio"] == 0.35
    results["energy"]["mode"]["energy"] = 0.8  # 20 % better than the base in the mode: short of the margin
    verdict = experts.owns_its_style(results, "energy", env)
    assert verdict["sampled/by_margin"] == 1.0 and verdict["mode/by_margin"] == 0.0 and verdict["owns"] == 0.0
    results["posture"]["sampled"]["abs_angle"] = 0.04  # better than the base, but smooth's torso is straighter still
    results["smooth"]["sampled"]["abs_angle"] = 0.03
    assert experts.owns_its_style(results, "posture", env)["sampled/leads"] == 0.0
    results["speed"]["sampled"]["return"] = 25.0  # faster, at a quarter of the base's return
    assert experts.owns_its_style(results, "speed", env)["owns"] == 0.0


def test_a_worker_process_computes_the_experts_content_keys_of_the_job():
    """The worker gets the job's unresolved config (pickled): budgets the expert config overrides
    must not be resolved before it does, or the worker would build under another key."""
    import pickle

    cfg = compose_cfg(["stage=experts", "profile=smoke"])
    copy = pickle.loads(pickle.dumps(cfg))
    assert [experts.content_key(copy, s) for s in cfg.env.styles] == [experts.content_key(cfg, s) for s in cfg.env.styles]
    resolved = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
    assert experts.content_key(resolved, "smooth") != experts.content_key(cfg, "smooth")  # the pitfall


def test_expert_workers_start_inside_a_joblib_sweep_job():
    """A joblib sweep job (a loky worker) has 'loky' as its default start method, which a spawned expert
    worker cannot set up: without `spawnable` every worker died at birth (BrokenProcessPool), which
    ended the whole sweep the first time a sweep built the experts."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from joblib import Parallel, delayed

    def square_in_a_spawned_pool(x):  # a local function: cloudpickle sends it by value to the loky worker
        from styleshot.store.workers import spawnable

        method = multiprocessing.get_start_method(allow_none=True)
        with spawnable(), ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
            result = pool.submit(pow, x, 2).result()
        return method, result, multiprocessing.get_start_method(allow_none=True)

    out = Parallel(n_jobs=2, backend="loky")(delayed(square_in_a_spawned_pool)(x) for x in (3, 4))
    assert [r for _, r, _ in out] == [9, 16]
    assert all(before == after == "loky" for before, _, after in out)  # put back for the rest of the job


def constrained(statistic: str, reference: float = 0.4, base_return: float = 3000.0, hold_frames: int = 0, **env):
    cfg = compose_cfg([*SMOKE, "env.expert_constraint=true", *[f"env.{k}={v}" for k, v in env.items()]])
    return experts.ConstrainedExpert(statistic, reference, reward_per_step=3.0, base_return=base_return, env_cfg=cfg.env,
                                     hold_frames=hold_frames)


def batch_of(style_reward: float, ends: dict | None = None, env_reward: float = 1.0):
    """Ten steps of one env; `ends`: {step: True} where an episode ends."""
    from tensordict import TensorDict

    done = torch.zeros(10, 1, dtype=torch.bool)
    for step in ends or {}:
        done[step] = True
    return TensorDict({"next": {"style_reward": torch.full((10, 1), style_reward), "env_reward": torch.full((10, 1), env_reward),
                                "done": done}}, batch_size=[10])


def test_a_constrained_experts_multiplier_rises_while_it_misses_its_target_and_falls_past_it():
    """The target is style_margin + expert_constraint_margin past the base (0.35: ×0.65, or ×1.35 for speed);
    λ starts with the bonus at expert_constraint_init of the env reward a step at the base's statistic (exp(−1) for
    the lower-is-more statistics, 1 for speed), and stays in [1e-3 λ0, max]."""
    smooth = constrained("action_change", reference=0.4)
    assert smooth.target == pytest.approx(0.4 * 0.65) and smooth.multiplier == pytest.approx(0.3 * 3.0 / math.exp(-1))
    start = smooth.multiplier
    saved = smooth.state_dict()
    weight, metrics = smooth.start_iteration(1, batch_of(-0.4))  # |Δa| still at the base's: above its target
    assert weight > start and metrics["train/expert_statistic"] == pytest.approx(0.4) and metrics["train/expert_multiplier"] == weight
    for _ in range(3):
        weight, _ = smooth.start_iteration(2, batch_of(-0.1))  # well below the target
    assert weight < start
    resumed = constrained("action_change", reference=0.4)
    resumed.load_state_dict(smooth.state_dict())  # what a resumed build's checkpoint carries
    assert resumed.multiplier == smooth.multiplier != saved["multiplier"]
    speed = constrained("x_vel", reference=2.0)
    assert speed.target == pytest.approx(2.0 * 1.35)
    slow, _ = speed.start_iteration(1, batch_of(2.0))
    fast, _ = constrained("x_vel", reference=2.0).start_iteration(1, batch_of(3.5))
    assert fast < 0.3 * 3.0 < slow  # slower than the target raises λ, faster lowers it
    capped = constrained("energy", reference=0.5, expert_constraint_max=0.5)
    for _ in range(50):
        weight, _ = capped.start_iteration(1, batch_of(-0.9))
    assert weight == 0.5
    held = constrained("action_change", reference=0.4, hold_frames=20)  # the actor moves after 20 frames
    first, _ = held.start_iteration(1, batch_of(-0.4))
    second, _ = held.start_iteration(2, batch_of(-0.4))
    third, _ = held.start_iteration(3, batch_of(-0.4))
    assert first == second == start < third
    resumed = constrained("action_change", reference=0.4, hold_frames=20)
    resumed.load_state_dict(held.state_dict())
    assert resumed.frames == 30


def test_a_constrained_experts_bonus_is_positive_and_rises_with_its_style():
    """exp(−statistic / the base's) in (0, 1] a step for smooth, energy and posture (a step alive always pays), ẋ / the
    base's for speed, times the weight, on top of the env reward."""
    smooth = constrained("action_change", reference=0.4)
    at_base, smoother, still = (smooth.mix(torch.tensor([3.0]), torch.tensor([r]), 2.0).item() for r in (-0.4, -0.2, 0.0))
    assert at_base == pytest.approx(3.0 + 2.0 * math.exp(-1)) and at_base < smoother < still == pytest.approx(5.0)
    assert smooth.mix(torch.tensor([3.0]), torch.tensor([-4.0]), 2.0).item() > 3.0  # never below the env reward
    speed = constrained("x_vel", reference=2.0)
    assert speed.mix(torch.tensor([3.0]), torch.tensor([3.0]), 2.0).item() == pytest.approx(3.0 + 2.0 * 1.5)


def test_a_constrained_experts_return_floor_lowers_its_weight_while_episodes_end_short():
    """μ rises with each finished episode below expert_constraint_return_floor × the base's return (episodes carried
    across batches), the weight is λ / (1 + μ) and λ holds while μ > 0; episodes past the floor bring μ back to 0."""
    energy = constrained("energy", reference=0.5, base_return=1000.0)  # floor: 600
    lam = energy.multiplier
    weight, metrics = energy.start_iteration(1, batch_of(-0.9, ends={9: True}, env_reward=10.0))  # one episode: 100
    assert energy.floor_multiplier == pytest.approx(1 - 100 / 600)
    assert weight == pytest.approx(energy.multiplier / (1 + energy.floor_multiplier)) and energy.multiplier == lam
    assert metrics["train/expert_episode_return"] == pytest.approx(100.0)
    energy.start_iteration(2, batch_of(-0.9, env_reward=50.0))  # no episode ends: 500 carried
    saved = energy.state_dict()
    _, metrics = energy.start_iteration(3, batch_of(-0.9, ends={4: True}, env_reward=200.0))  # 500 + 1000 ≥ 600
    assert metrics["train/expert_episode_return"] == pytest.approx(1500.0)
    assert energy.floor_multiplier == 0.0  # 1 − 1500/600 < −(1 − 100/600): μ back to 0
    resumed = constrained("energy", reference=0.5, base_return=1000.0)
    resumed.load_state_dict(saved)
    resumed.start_iteration(3, batch_of(-0.9, ends={4: True}, env_reward=200.0))
    assert resumed.floor_multiplier == energy.floor_multiplier and resumed.running == energy.running


def test_the_statistic_reward_sums_to_the_graded_statistic():
    """StatisticReward's per-step shares, signed, average over an episode to `behaviour_statistics`
    (|Δa|: T − 1 changes over T steps)."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from styleshot.algos.sac import make_sac_actor
    from styleshot.envs import make_env
    from styleshot.envs.hopper import LOWER_IS_MORE, StatisticReward, behaviour_statistics

    cfg = compose_cfg(SMOKE)
    for statistic, lower in LOWER_IS_MORE.items():
        env = make_env(cfg.env, seed=1, style_reward=StatisticReward(statistic))
        torch.manual_seed(0)
        actor = make_sac_actor(11, env.action_spec_unbatched, [32, 32])
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            td = env.rollout(30, actor, break_when_any_done=True)
        steps = td.shape[0]
        graded = behaviour_statistics(td["action"], td["next", "observation"])[statistic]
        share = td["next", "style_reward"].mean().item() * (-1 if lower else 1)
        expected = graded * (steps - 1) / steps if statistic == "action_change" else graded
        assert share == pytest.approx(expected, rel=1e-4), statistic
        assert torch.equal(td["next", "env_reward"], td["next", "reward"])


@pytest.mark.long
def test_constrained_experts_train_on_their_multiplier_and_have_keys_of_their_own(in_tmp):
    cfg = compose_cfg(["stage=experts", *SMOKE, "profile.expert_frames=200", "env.expert_constraint=true",
                       "env.action_regime=policy", *store_overrides(in_tmp)])
    plain = compose_cfg(["stage=experts", *SMOKE, "profile.expert_frames=200", *store_overrides(in_tmp)])
    assert experts.content_key(cfg, "smooth") != experts.content_key(plain, "smooth")
    assert pretrain.content_key(cfg, 42) == pretrain.content_key(plain, 42)  # the same base
    dispatch(cfg)
    client = client_for(in_tmp)
    built = [r for r in all_runs(client) if "expert.style" in r.data.params]
    assert sorted(r.data.params["expert.style"] for r in built) == sorted(STYLES)
    for run in built:
        history = sorted(client.get_metric_history(run.info.run_id, "train/expert_multiplier"), key=lambda m: m.step)
        assert len(history) >= 2 and len({m.value for m in history}) > 1  # λ moves with each batch
        assert run.data.metrics["train/expert_target"] > 0
