"""Stage `experts` at smoke: four shaped fine-tunes of one base policy, found again by content key."""

from __future__ import annotations

import torch
from omegaconf import OmegaConf

from conftest import SMOKE, all_runs, client_for, compose_cfg, store_overrides
from styleshot.run import dispatch
from styleshot.stages import experts, pretrain

STYLES = ["smooth", "energy", "posture", "speed"]
STATS = ["return", "action_change", "energy", "abs_angle", "height", "x_vel"]


def test_experts_are_warm_started_fine_tunes_reused_by_key(in_tmp):
    cfg = compose_cfg(["stage=experts", *SMOKE, "profile.expert_frames=200", *store_overrides(in_tmp)])
    results = dispatch(cfg)
    client = client_for(in_tmp)
    runs = all_runs(client)
    stages = sorted(r.data.tags["styleshot.stage"] for r in runs)
    assert stages == ["experts"] * 5 + ["pretrain"]  # base, 4 experts, this job
    (job,) = [r for r in runs if "styleshot.content_key" not in r.data.tags]
    for style in STYLES:
        for stat in STATS:
            assert job.data.metrics[f"expert/{style}/{stat}"] == results[style][stat]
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


def test_an_expert_owns_its_style_only_when_it_leads_the_others_on_its_statistic():
    row = lambda **kw: {"return": 100.0, "action_change": 1.0, "energy": 1.0, "abs_angle": 0.1, "height": 1.2,  # noqa: E731
                        "x_vel": 1.0, **kw}
    results = {"smooth": row(action_change=0.5), "energy": row(energy=0.5), "posture": row(abs_angle=0.05),
               "speed": row(x_vel=2.0, **{"return": 70.0}), "base": row(**{"return": 200.0})}
    owns = {s: experts.owns_its_style(results, s, STYLES) for s in STYLES}
    assert all(o["leads"] == 1.0 for o in owns.values())
    assert owns["speed"]["return_ratio"] == 0.35 and owns["smooth"]["return_ratio"] == 0.5
    results["energy"]["energy"] = 1.0  # a tie with the others is no lead
    assert experts.owns_its_style(results, "energy", STYLES)["leads"] == 0.0
    results["posture"]["height"] = 1.1  # upright, but lower than the others
    assert experts.owns_its_style(results, "posture", STYLES)["leads"] == 0.0
    results["speed"]["x_vel"] = 0.5  # the slowest is not the speed expert
    assert experts.owns_its_style(results, "speed", STYLES)["leads"] == 0.0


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
        from styleshot.stages.experts import spawnable

        method = multiprocessing.get_start_method(allow_none=True)
        with spawnable(), ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
            result = pool.submit(pow, x, 2).result()
        return method, result, multiprocessing.get_start_method(allow_none=True)

    out = Parallel(n_jobs=2, backend="loky")(delayed(square_in_a_spawned_pool)(x) for x in (3, 4))
    assert [r for _, r, _ in out] == [9, 16]
    assert all(before == after == "loky" for before, _, after in out)  # put back for the rest of the job
