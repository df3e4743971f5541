"""stage=finetune at smoke, on the session's chain store: what it logs, the demo round trip, bad input."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch

from conftest import SMOKE, check_kept_weights, client_for, compose_cfg, gif_frames, recording_rewards, run_cli, runs_by_stage, store_overrides
from styleshot import StyleshotError
from styleshot.algos.checkpoint import load_checkpoint
from styleshot.features import HOPPER_FEATURE_DIM
from styleshot.run import dispatch
from styleshot.stages import discriminator, experts, pretrain

STYLES = ["smooth", "energy", "posture", "speed"]


def in_store(tmp, overrides):
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp)
        mp.setenv("STYLESHOT_LAUNCH_DIR", str(tmp))
        cfg = compose_cfg(["stage=finetune", *SMOKE, *store_overrides(tmp), *overrides])
        return cfg, dispatch(cfg)


@pytest.fixture(scope="module")
def mix_0011(chain):
    tmp = chain[0]
    from torchrl.objectives import SACLoss

    before = {r.info.run_id for r in runs_by_stage(client_for(tmp)).get("finetune", [])}  # a sweep's mix_0011 runs
    with recording_rewards(SACLoss) as consumed:
        cfg, result = in_store(tmp, ["style=mix_0011"])
    (run,) = [r for r in runs_by_stage(client_for(tmp))["finetune"] if r.info.run_id not in before]
    return tmp, cfg, result, run, consumed


def test_each_iteration_logs_the_rewards_and_the_weight_anneals(mix_0011):
    tmp, cfg, _, run, _ = mix_0011
    client = client_for(tmp)
    history = {k: [m.value for m in sorted(client.get_metric_history(run.info.run_id, k), key=lambda m: m.step)]
               for k in ("train/style_weight", "train/env_reward", "train/style_reward", "train/total_reward")}
    iterations = cfg.finetune.total_frames // cfg.finetune.frames_per_batch
    assert all(len(v) == iterations for v in history.values())
    w = history["train/style_weight"]
    assert w[0] == pytest.approx(0.1) and w[-1] == pytest.approx(1.0) and w == sorted(w)
    assert max(history["train/style_reward"]) > 0  # windows filled and were scored


def mixing_weights(batches) -> list[float]:
    """Per batch the loss consumed: the one w with reward = env_reward + w · style_reward (asserted)."""
    weights = []
    for td in batches:
        reward, env_r, style_r = (td[k].flatten() for k in (("next", "reward"), ("next", "env_reward"), ("next", "style_reward")))
        scored = style_r > 0
        assert scored.any()
        w = ((reward - env_r)[scored] / style_r[scored]).mean().item()
        assert torch.allclose(reward, env_r + w * style_r, atol=1e-5)
        weights.append(w)
    return weights


def test_the_sac_loss_consumes_env_plus_the_current_weight_times_style(mix_0011):
    """Eq. 3 at sampling: every minibatch of iteration c is mixed with s_w(c), not a stale weight."""
    from styleshot.reward.schedules import make_schedule

    _, cfg, _, _, consumed = mix_0011
    schedule = make_schedule(cfg.schedule, cfg.finetune.schedule_scale)
    per_batch = cfg.finetune.frames_per_batch
    first = -(-cfg.finetune.learning_starts // per_batch)  # the first iteration that updates
    iterations = range(first, cfg.finetune.total_frames // per_batch + 1)
    expected = [schedule(c) for c in iterations for _ in range(per_batch)]  # utd 1: one update per frame
    assert len(consumed) == len(expected)
    assert mixing_weights(consumed) == pytest.approx(expected, abs=1e-4)
    assert len(set(expected)) > 5  # the weight moved while the loss trained


@pytest.mark.long
def test_env_weight_zero_trains_on_the_weighted_style_term_alone(chain):
    """reward.env_weight=0 (the diagnostic's style-alone form): every transition the SAC loss reads has
    reward = s_w(c) · style_reward exactly, whatever the env paid."""
    from torchrl.objectives import SACLoss

    from styleshot.reward.schedules import make_schedule

    with recording_rewards(SACLoss) as consumed:
        cfg, _ = in_store(chain[0], ["style=smooth", "reward.env_weight=0", "finetune.total_frames=200"])
    schedule = make_schedule(cfg.schedule, cfg.finetune.schedule_scale)
    per_batch = cfg.finetune.frames_per_batch
    first = -(-cfg.finetune.learning_starts // per_batch)
    expected = [schedule(c) for c in range(first, cfg.finetune.total_frames // per_batch + 1) for _ in range(per_batch)]
    assert len(consumed) == len(expected)
    for td, weight in zip(consumed, expected):
        nxt = td["next"]
        assert torch.allclose(nxt["reward"], weight * nxt["style_reward"], atol=1e-6)
        assert (nxt["env_reward"] != 0).any()  # the env did pay: it is left out
    assert any((td["next", "style_reward"] > 0).any() for td in consumed)


def test_the_buffer_keeps_both_rewards_unweighted(mix_0011):
    _, _, result, _, _ = mix_0011
    state = load_checkpoint(result["checkpoint"], "sac")
    nxt = state["buffer"]["next"]
    assert torch.equal(nxt["reward"], nxt["env_reward"])  # the mix happens at sampling only
    assert (nxt["style_reward"] > 0).any() and (nxt["style_reward"] >= 0).all()


def test_eval_is_graded_by_an_independent_discriminator_beside_the_reward_one(mix_0011):
    tmp, cfg, result, run, _ = mix_0011
    m = run.data.metrics
    for prefix in ("eval", "eval/reward_disc", "eval/base", "eval/base/reward_disc"):
        assert {f"{prefix}/style_cos", f"{prefix}/style_mse", f"{prefix}/top2_accuracy"} <= set(m), prefix
        z = [m[f"{prefix}/style_vector_{s}"] for s in STYLES]
        assert sum(z) == pytest.approx(1.0, abs=1e-5)
    assert m["eval/style_cos"] != m["eval/reward_disc/style_cos"]  # two different graders
    assert [m[f"target/{s}"] for s in STYLES] == pytest.approx([0, 0, 2 ** -0.5, 2 ** -0.5])
    grader_key = discriminator.content_key(discriminator.grader_cfg(cfg), 43, "heldout")
    graders = [r for r in runs_by_stage(client_for(tmp))["discriminator"]
               if r.data.tags.get("styleshot.content_key") == grader_key]
    assert len(graders) == 1 and graders[0].data.params["discriminator.fit_seed"] == "43"
    grader = graders[0].data
    assert grader.params["discriminator.fit_on"] == "heldout"
    # Another family than the reward's, scored only on what it never saw: its k-fold and the train split.
    assert grader.params["discriminator.name"] == "random_forest" != cfg.discriminator.name
    assert {"cv/macro_f1", "cv/accuracy", "train/macro_f1"} <= set(grader.metrics)
    assert not any(k.startswith(("test/", "val/")) for k in grader.metrics), sorted(grader.metrics)
    for prefix in ("eval/deterministic", "eval/base/deterministic"):  # the mode's view beside the sampled one
        assert {f"{prefix}/return", f"{prefix}/style_cos", f"{prefix}/top2_accuracy"} <= set(m), prefix
    names = {f.path for f in client_for(tmp).list_artifacts(run.info.run_id)}
    assert {"policy.pt", "checkpoint.pt"} <= names
    # The behaviour beside ẑ: the four statistics of both policies in both views, and the fine-tune's ratio to the base.
    for view in ("eval", "eval/deterministic"):
        for stat in ("action_change", "energy", "abs_angle", "x_vel"):
            base = m[view.replace("eval", "eval/base", 1) + f"/stats/{stat}"]
            assert m[f"{view}/stats/{stat}_ratio"] == pytest.approx(m[f"{view}/stats/{stat}"] / base)
    assert m["eval/stats/action_change"] > m["eval/deterministic/stats/action_change"]  # sampling noise moves the actions more


@pytest.mark.long
def test_a_demo_round_trip_infers_its_target_and_fine_tunes_toward_it(chain, tmp_path):
    tmp, cfg, _ = chain
    policy = experts.ensure(cfg, "energy")
    demo = tmp_path / "energy_demo.h5"
    out = run_cli(["record", "--policy", str(policy), "--out", str(demo), "--style", "energy", "profile=smoke"],
                  cwd=tmp_path, module="styleshot.demo")
    assert out.returncode == 0, out.stderr
    dcfg, result = in_store(tmp, ["style=demo", f"style.demo={demo}", "finetune.total_frames=60"])
    (run,) = [r for r in runs_by_stage(client_for(tmp))["finetune"] if r.data.params.get("style.name") == "demo"]
    m = run.data.metrics
    z = np.array([m[f"demo/style_vector_{s}"] for s in STYLES])
    assert z.sum() == pytest.approx(1.0, abs=1e-5) and 0 < m["demo/confidence"] <= 1
    assert m["demo/windows"] == dcfg.profile.max_episode_steps - dcfg.reward.window + 1
    assert np.allclose(result["target"], z / np.linalg.norm(z), atol=1e-6)  # z_target = normalised mean ẑ
    assert sum(m[f"demo/alg2/proba_{s}"] for s in STYLES) == pytest.approx(1.0)
    (entry,) = client_for(tmp).get_run(run.info.run_id).inputs.dataset_inputs  # lineage: the demo is the run's input
    assert entry.dataset.name == "energy_demo" and {t.key: t.value for t in entry.tags}["mlflow.data.context"] == "demo"


@pytest.mark.parametrize("make_demo, message", [
    (lambda p: None, "does not exist"),
    (lambda p: np.savez(p, observations=np.zeros((0, 11)), actions=np.zeros((0, 3))), "is empty"),
    (lambda p: np.savez(p, observations=np.zeros((10, 11)), actions=np.zeros((10, 3))), "shorter than the 40-step"),
    (lambda p: np.savez(p, observations=np.zeros((50, 17)), actions=np.zeros((50, 6))), "recorded on another env"),
    (lambda p: np.savez(p, observations=np.full((50, 11), np.nan), actions=np.zeros((50, 3))), "NaN or inf"),
    (lambda p: p.write_bytes(b"PK\x03\x04 cut short"), "is not an .npz with `observations` and `actions`"),  # truncated
])
def test_bad_demos_get_one_sentence_before_anything_runs(tmp_path, make_demo, message):
    path = tmp_path / "demo.npz"
    make_demo(path)
    cfg = compose_cfg(["stage=finetune", *SMOKE, "tracking=none", "style=demo", f"style.demo={path}"])
    with pytest.raises(StyleshotError, match=message):
        dispatch(cfg)


@pytest.mark.long
def test_a_shorter_scoring_window_and_a_normalised_style_term(chain):
    """finetune.probe.score_window=10 scores 10-step windows with a GB fitted on them (its first batch is scored
    where 40-step windows are not yet full) while the grade keeps 40; finetune.probe.normalize scales the style
    term by the env reward's running |r|, and the loss consumes that mix."""
    from torchrl.objectives import SACLoss

    tmp = chain[0]
    with recording_rewards(SACLoss) as consumed:
        cfg, result = in_store(tmp, ["style=smooth", "finetune.probe.score_window=10", "finetune.probe.normalize=true", "seed=5"])
    client = client_for(tmp)
    (run,) = [r for r in runs_by_stage(client)["finetune"] if r.data.params.get("finetune.probe.score_window") == "10"]
    history = lambda key: [m.value for m in sorted(client.get_metric_history(run.info.run_id, key), key=lambda m: m.step)]  # noqa: E731
    assert history("train/style_window_fraction")[0] > 0.5  # steps 10..20 of the first 20-frame batch
    windows = {r.data.params.get("discriminator.window") for r in runs_by_stage(client)["discriminator"]}
    assert {"10", "40"} <= windows
    scale = history("train/style_scale")
    assert scale[0] > 0 and all(v != 1.0 for v in scale)
    td = consumed[-1]
    env_r, style_r, reward = (td[k].flatten() for k in (("next", "env_reward"), ("next", "style_reward"), ("next", "reward")))
    assert torch.allclose(reward, env_r + 1.0 * scale[-1] * style_r, atol=1e-4)  # the schedule's last weight is 1
    assert 0 < result["final"]["eval/style_cos"] <= 1 and 0 < result["final"]["eval/reward_disc/style_cos"] <= 1


@pytest.mark.long
def test_the_fine_tune_keeps_its_own_target_entropy_not_the_bases(chain):
    """finetune.probe.target_entropy reaches the SAC loss: the warm start loads the base's networks and α,
    not the base's target entropy (a buffer of the loss, which it once overwrote)."""
    tmp = chain[0]
    _, result = in_store(tmp, ["style=smooth", "finetune.probe.target_entropy=-7", "finetune.total_frames=200", "seed=9"])
    loss = load_checkpoint(result["checkpoint"])["loss"]
    assert loss["_target_entropy"].item() == -7.0
    cfg = compose_cfg(["stage=finetune", *SMOKE, *store_overrides(tmp)])
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp)
        base = load_checkpoint(pretrain.ensure(cfg, "checkpoint.pt"))["loss"]
    assert base["_target_entropy"].item() == -3.0  # -|A|, the base's own


@pytest.mark.parametrize("overrides, message", [
    (["reward.window=1"], "reward.window must be at least 2 steps, got 1"),
    (["finetune.probe.score_window=2"], "finetune.probe.score_window must be null or a whole number of steps from 3 to reward.window"),
    (["finetune.probe.score_window=41"], r"from 3 to reward.window \(40\), got 41"),
    (["finetune.probe.score_window=10", "reward.observe_style=true"], "cannot be combined"),
    (["env=overcooked", "algo=ppo", "finetune.probe.observe_features=true"], "are for Hopper: an Overcooked policy does not read"),
    (["env=overcooked", "algo=ppo", "finetune.probe.observe_action=true"], "are for Hopper: an Overcooked policy does not read"),
    (["finetune.algo=ppo", "finetune.probe.observe_action=true"], "finetune.algo=ppo cannot be combined with reward.observe_style"),
    (["finetune.probe.score_window=10", "finetune.probe.observe_action=true"], "cannot be combined"),
    (["schedule.c_min=50", "schedule.c_max=50"], r"schedule.c_max \(50\) must be greater than schedule.c_min \(50\)"),
    (["schedule=constant", "schedule.w=null"], "schedule=constant needs schedule.w"),
    (["discriminator.window=20"], r"discriminator.window \(20\) must equal reward.window \(40\)"),
    (["style=vector", "style.vector=[0,0,0,0]"], "all zeros"),
    (["style=vector", "style.vector=[1,0]"], "has 2 entries but this env has 4 styles"),
    (["finetune.probe.task_floor=1.5"], "finetune.probe.task_floor is a share of the base's return, from 0 to 1, got 1.5"),
    (["finetune.probe.constraint_lr=0"], "finetune.probe.constraint_lr and finetune.probe.constraint_max must be above 0, got 0"),
    (["finetune.probe.constraint_episodes=0"], "finetune.probe.constraint_episodes must be a whole number of episodes, 1 or more, got 0"),
    (["env=overcooked", "algo=ppo", "finetune.probe.task_constraint=true"], "finetune.probe.task_constraint reads one agent's episode return"),
    (["finetune.base_buffer_frames=-1"], "finetune.base_buffer_frames must be a whole number of frames, 0 or more"),
    (["finetune.probe.actor_lr=0"], r"finetune.probe.actor_lr is a SAC fine-tune's actor learning rate, a number above 0; got 0.0 "),
    (["finetune.probe.actor_lr=1e-5", "finetune.algo=ppo", "finetune.base_buffer_frames=0"], r"got 1e-05 for a finetune.algo=ppo fine-tune"),
    (["finetune.start_kl=-1"], r"finetune.start_kl is the weight of a SAC fine-tune's KL to its starting actor, 0 or more; got -1.0 "),
    (["finetune.start_kl=1", "finetune.algo=ppo", "finetune.base_buffer_frames=0"], r"got 1.0 for a finetune.algo=ppo fine-tune \(PPO's clip"),
    (["finetune.base_buffer_frames=100", "finetune.algo=ppo"], "finetune.base_buffer_frames replays a SAC base's replay buffer"),
    (["finetune.probe.noise_correlation=0.9", "env.action_regime=mode_noise"], "finetune.probe.noise_correlation correlates "
     "the policy's own draws, and env.action_regime=mode_noise collects at the mode plus fixed noise"),
])
def test_bad_fine_tune_settings_get_one_sentence_before_anything_runs(overrides, message):
    cfg = compose_cfg(["stage=finetune", *SMOKE, "tracking=none", *overrides])
    with pytest.raises(StyleshotError, match=message):
        dispatch(cfg)


def test_the_cli_prints_the_sentence_and_exits_2(tmp_path):
    out = run_cli(["profile=smoke", "reward.window=1"], cwd=tmp_path)
    assert out.returncode == 2 and out.stderr.strip().splitlines()[-1] == "error: reward.window must be at least 2 steps, got 1."


@pytest.mark.long
def test_a_fine_tune_sweep_reports_the_gain_over_original_rl_beside_the_paper(chain):
    tmp = chain[0]
    job = ["profile=smoke", "style=mix_0011", "finetune.total_frames=60"]
    control = run_cli([*job, "seed=42", "finetune/method=paper", "reward.alpha=0"], cwd=tmp)  # seed 42's α = 0 control
    assert control.returncode == 0, control.stderr[-2000:]
    sweep = run_cli([*job, "-m", "seed=42,56"], cwd=tmp)
    assert sweep.returncode == 0, sweep.stderr[-2000:]
    # Each job ends with the summary: base and fine-tune side by side, and the verdict on the target.
    tables = [part.split("\n\n")[0] for part in sweep.stdout.split("finetune: ")[1:]]
    assert len(tables) == 2
    for seed, table in zip((42, 56), tables):
        lines = table.splitlines()
        assert lines[1].split() == ["return", "smooth", "energy", "posture", "speed", "cos", "top2", "accuracy"]
        assert [l[:24].strip() for l in lines[2:7]] == ["base (sampled)", "fine-tune (sampled)", "base (mode)",
                                                          "fine-tune (mode)", "target"]
        assert lines[6].split()[1:] == ["0.000", "0.000", "0.500", "0.500"]
        verdict = re.fullmatch(r"Target posture \+ speed \(sampled / mode\): the top 2 (yes|no) / (yes|no); return "
                               r"(\d+\.\d\d) / (\d+\.\d\d) × the base's; abs_angle \S+ / \S+ ×, x_vel \S+ / \S+ × "
                               r"\(its way: (yes|no) / (yes|no)\)( \(the base's own weights, kept: [^)]*\))?"
                               r"(\.|; α = 0 control: .*\.)", lines[7])
        assert verdict is not None, lines[7]  # the default method (anchored); seed 42's α = 0 control beside it
        assert ("; α = 0 control: the top 2 " in lines[7]) == (seed == 42), lines[7]
        assert lines[8].split() == ["behaviour", "action_change", "energy", "abs_angle", "x_vel"]
        assert [l[:24].strip() for l in lines[9:15]] == ["base (sampled)", "fine-tune (sampled)", "÷ base", "base (mode)",
                                                           "fine-tune (mode)", "÷ base"]
    out = run_cli([], cwd=tmp, module="styleshot.report")
    assert out.returncode == 0, out.stderr
    section = out.stdout.split("### Fine-tunes beside the Original-RL control")[1]
    (row,) = [l for l in section.splitlines() if l.startswith("| 42,56 ")]
    cells = [c.strip() for c in row.strip().strip("|").split("|")]
    assert cells[1] == "2"  # n, beside the seeds
    gain, ci = cells[6].split(" [")
    low, high = (float(x) for x in ci.split("]")[0].split(", "))
    assert low <= float(gain) <= high and ci.endswith("(n=2)")
    assert cells[9:11] == ["0.9113", "0.2244"]  # the paper's Table 2 row for 0_0_1_1
    assert "–" not in cells[-2:] and cells[-1].count("±") == 2  # the mode's return and cos (base) beside
    parent = client_for(tmp).search_runs([run.info.experiment_id for run in runs_by_stage(client_for(tmp))["finetune"]][:1],
                                         filter_string="tags.`styleshot.sweep` = 'true'",
                                         order_by=["attributes.start_time DESC"], max_results=1)[0]
    figure = client_for(tmp).list_artifacts(parent.info.run_id, "report")
    assert [f.path for f in figure] == ["report/returns.png"] and figure[0].file_size > 5_000  # Figs. 4/5
    # The steering-reward diagnostic: each run's train/style_reward, first fifth → last fifth, averaged.
    children = client_for(tmp).search_runs([parent.info.experiment_id],
                                           filter_string=f"tags.`mlflow.parentRunId` = '{parent.info.run_id}'")
    first, last = ([r.data.metrics[f"train/style_reward_{k}_fifth"] for r in children] for k in ("first", "last"))
    rows = [[c.strip() for c in l.strip().strip("|").split("|")]
            for l in out.stdout.split("### Does the style reward climb?")[1].splitlines() if l.startswith("|")]
    (row,) = [cells for cells in rows if cells[0] == "2"]  # n = 2 (only the seed varies)
    climb = row[-1]
    assert climb.startswith(f"{sum(first) / 2:.4g} ± ") and f"→ {sum(last) / 2:.4g} ± " in climb
    # The behaviour beside ẑ: each statistic ÷ the base's, averaged over the seeds, in both views.
    section = out.stdout.split("### Behaviour beside ẑ")[1].split("###")[0]
    header, _, *cells = [[c.strip() for c in l.strip().strip("|").split("|")] for l in section.splitlines() if l.startswith("|")]
    (row,) = cells
    at = header.index("action_change ÷ base (sampled)")
    assert header[at - 1] == "n" and header[at + 4] == "action_change ÷ base (mode)" and row[at - 1] == "2"
    ratios = [r.data.metrics["eval/deterministic/stats/x_vel_ratio"] for r in children]
    assert row[header.index("x_vel ÷ base (mode)")].startswith(f"{sum(ratios) / 2:.4g} ± ")


@pytest.mark.long
def test_stage_evaluate_grades_a_checkpoint_like_the_fine_tune_does(mix_0011):
    tmp, _, result, run, _ = mix_0011
    evaluated = lambda: len(runs_by_stage(client_for(tmp)).get("evaluate", []))  # noqa: E731 - other tests share the store
    before = evaluated()
    cfg, metrics = in_store(tmp, ["stage=evaluate", f"evaluate.policy={result['policy']}", "style=mix_0011"])
    for key in ("eval/return", "eval/style_cos", "eval/top2_accuracy", "eval/reward_disc/style_cos"):
        assert metrics[key] == pytest.approx(run.data.metrics[key], abs=1e-6), key  # deterministic rollouts
    assert evaluated() == before + 1  # one run, and no prerequisite rebuilt under the stage's name


def test_a_fine_tune_logs_its_reward_curves_and_style_vector_plots(mix_0011):
    tmp, _, _, run, _ = mix_0011
    plots = {f.path: f.file_size for f in client_for(tmp).list_artifacts(run.info.run_id, "plots")}
    assert set(plots) == {"plots/training_rewards.png", "plots/style_vector.png"}
    assert all(size > 5_000 for size in plots.values())  # drawn figures, not empty files


@pytest.mark.parametrize("observed, extra", [("observe_style", 4), ("observe_features", 4 + HOPPER_FEATURE_DIM),
                                             ("observe_action", 4 + 3)])
@pytest.mark.long
def test_observe_style_feeds_the_running_z_hat_to_actor_and_critic_and_evaluates(chain, observed, extra):
    from styleshot.algos.checkpoint import actor_obs_key
    from styleshot.algos.registry import load_actor
    from styleshot.envs import make_env

    tmp = chain[0]
    setting = "reward.observe_style" if observed == "observe_style" else f"finetune.probe.{observed}"  # a probe's
    cfg, result = in_store(tmp, ["style=mix_0011", f"{setting}=true", "finetune.total_frames=100", "seed=7"])
    policy = load_checkpoint(result["policy"])
    assert policy["obs_key"] == "observation_style" and policy["obs_dim"] == 11 + extra
    first = policy["actor"]["module.0.module.0.0.weight"]
    assert first.shape[-1] == 11 + extra and first[:, 11:].abs().sum() > 0  # the extra inputs started at 0 and learned
    buffer = load_checkpoint(result["checkpoint"])["buffer"]
    z = buffer["observation_style"][:, 11:15]
    if observed == "observe_features":  # the window's standardised features follow ẑ, zeros until it fills
        features = buffer["observation_style"][:, 15:]
        assert torch.equal(features.abs().sum(-1) > 0, z.sum(-1) > 0)
    if observed == "observe_action":  # the action just taken: the next step's observation holds it
        assert torch.equal(buffer["next"]["observation_style"][:, 15:], buffer["action"])
    assert torch.equal(buffer["observation_style"][:, :11], buffer["observation"])
    assert (z.sum(-1) == 0).any() and torch.allclose(z[z.sum(-1) > 0].sum(-1), torch.ones(1))  # zeros, then ẑ
    env = make_env(cfg.env, seed=0, num_envs=1)
    assert actor_obs_key(load_actor(result["policy"], env.action_spec_unbatched)) == "observation_style"
    env.close()
    _, metrics = in_store(tmp, ["stage=evaluate", f"evaluate.policy={result['policy']}", "style=mix_0011"])
    assert metrics["eval/return"] > 0 and 0 < metrics["eval/style_cos"] <= 1


@pytest.mark.long
def test_noise_correlation_collects_actions_that_change_less_and_logs_it(chain):
    """finetune.probe.noise_correlation: the same fine-tune (seed, base) collects with AR(1) noise, so its buffered
    actions change less from one step to the next (within an episode) than the white-noise run's."""
    tmp = chain[0]

    def action_change(correlation):
        cfg, result = in_store(tmp, ["style=mix_0011", "finetune.total_frames=200", "seed=11", "env.action_regime=policy",
                                     f"finetune.probe.noise_correlation={correlation}"])
        buffer = load_checkpoint(result["checkpoint"])["buffer"]
        action, done = buffer["action"], buffer["next"]["done"].reshape(-1)
        same_episode = ~done[:-1]  # a step and the next one in the same episode
        return ((action[1:] - action[:-1]) ** 2).sum(-1)[same_episode].mean().item()

    white, correlated = action_change(0.0), action_change(0.95)
    assert correlated < 0.6 * white
    runs = [r for r in runs_by_stage(client_for(tmp))["finetune"] if r.data.params.get("seed") == "11"]
    assert sorted(float(r.data.params["finetune.probe.noise_correlation"]) for r in runs) == [0.0, 0.95]


@pytest.mark.long
def test_under_mode_noise_a_fine_tune_collects_at_its_mode_plus_the_regimes_noise(chain):
    """env.action_regime=mode_noise: the same fine-tune (seed, base) collects at its mode plus fixed noise, so its
    buffered actions change far less from step to step than with the smoke base's own (wide) draws; the regime's
    chain collects its own dataset in that regime."""
    tmp = chain[0]

    def action_change(regime):
        cfg, result = in_store(tmp, ["style=mix_0011", "finetune.total_frames=200", "seed=13", f"env.action_regime={regime}"])
        buffer = load_checkpoint(result["checkpoint"])["buffer"]
        action, done = buffer["action"], buffer["next"]["done"].reshape(-1)
        same_episode = ~done[:-1]
        return (action[1:] - action[:-1]).abs().mean(-1)[same_episode].mean().item()

    own, regime = action_change("policy"), action_change("mode_noise")
    assert regime < 0.5 * own
    collects = {r.data.params.get("env.action_regime") for r in runs_by_stage(client_for(tmp))["collect"]}
    assert collects == {"policy", "mode_noise"}


@pytest.mark.long
def test_a_credited_fine_tune_logs_the_papers_score_and_the_credit_it_adds(chain):
    """finetune.probe.credit: each batch's style reward (what the loss reads) is the paper's score plus the credit term,
    both logged, and the credit is not zero."""
    tmp = chain[0]
    in_store(tmp, ["style=smooth", "finetune.total_frames=200", "seed=12", "finetune.probe.credit=1.0"])
    (run,) = [r for r in runs_by_stage(client_for(tmp))["finetune"] if r.data.params.get("finetune.probe.credit") == "1.0"]
    history = {k: [m.value for m in sorted(client_for(tmp).get_metric_history(run.info.run_id, k), key=lambda m: m.step)]
               for k in ("train/style_reward", "train/style_score", "train/style_credit")}
    assert len(history["train/style_score"]) == len(history["train/style_reward"]) >= 2
    assert [s + c for s, c in zip(history["train/style_score"], history["train/style_credit"])] == \
        pytest.approx(history["train/style_reward"], abs=1e-5)
    assert any(abs(c) > 1e-4 for c in history["train/style_credit"])
    assert {"train/style_score_first_fifth", "train/style_score_last_fifth"} <= set(run.data.metrics)


@pytest.mark.long
@pytest.mark.parametrize("observe", [False, True])
def test_a_ppo_fine_tune_mixes_at_collection_and_is_graded_the_same_way(chain, observe):
    tmp, sac_cfg, _ = chain
    before = {s: experts.content_key(sac_cfg, s) for s in STYLES}
    from torchrl.objectives.value import GAE

    with recording_rewards(GAE) as consumed:
        cfg, result = in_store(tmp, ["style=mix_0011", "algo=ppo", f"reward.observe_style={str(observe).lower()}", "seed=11"])
    assert {s: experts.content_key(cfg, s) for s in STYLES} == before  # the same SAC experts and discriminators
    (run,) = [r for r in runs_by_stage(client_for(tmp))["finetune"]
              if r.data.params.get("algo.name") == "ppo" and r.data.params.get("reward.observe_style") == str(observe)]
    history = {k: [m.value for m in sorted(client_for(tmp).get_metric_history(run.info.run_id, k), key=lambda m: m.step)]
               for k in ("train/style_weight", "train/env_reward", "train/style_reward", "train/total_reward")}
    assert len(history["train/style_weight"]) == cfg.finetune.total_frames // cfg.finetune.frames_per_batch
    # GAE reads batch c's reward mixed with s_w(c) (Eq. 3 at collection), the logged weight.
    assert mixing_weights(consumed) == pytest.approx(history["train/style_weight"], abs=1e-4)
    assert len(set(history["train/style_weight"])) > 5
    policy = load_checkpoint(result["policy"], "ppo")
    assert policy["obs_key"] == ("observation_style" if observe else "observation")
    assert {"eval/style_cos", "eval/base/style_cos", "eval/top2_accuracy"} <= set(run.data.metrics)


@pytest.mark.long
def test_a_fine_tune_repeats_exactly_with_its_seed(chain):
    tmp = chain[0]
    _, first = in_store(tmp, ["style=mix_0011", "finetune.total_frames=60", "seed=5"])
    torch.rand(1000)  # what ran before in the process must not change the fine-tune
    _, second = in_store(tmp, ["style=mix_0011", "finetune.total_frames=60", "seed=5"])
    a, b = load_checkpoint(first["policy"])["actor"], load_checkpoint(second["policy"])["actor"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert first["final"] == second["final"]


def test_a_candidate_with_no_whole_window_is_scored_by_its_return_and_logged_as_nan():
    """A candidate whose episodes all end before the first 40-step window has no style score: it is
    ranked by its return share, and the kept-weights summary logs its cos as NaN (it once raised)."""
    import math

    from styleshot.grading import TaskFloorSelector

    selector = object.__new__(TaskFloorSelector)
    selector.views, selector.floor = ("select", "select/deterministic"), 0.9
    selector.base = {"select/return": 1000.0, "select/deterministic/return": 2000.0, "select/reward_disc/style_cos": 0.4}
    fell = {"select/return": 30.0, "select/deterministic/return": 40.0}
    assert selector.score(fell) == (False, 0.02)
    logged = selector.kept_metrics(fell, kept_frames=5000)
    assert math.isnan(logged["select/last_style_cos"]) and logged["select/base_style_cos"] == 0.4
    assert logged["select/kept_frames"] == 5000.0 and logged["select/last_return_share"] == 0.02
    assert selector.score({"select/return": 950.0, "select/deterministic/return": 1900.0,
                           "select/reward_disc/style_cos": 0.7}) == (True, 0.7)


@pytest.mark.long
def test_keep_best_keeps_the_weights_that_keep_the_task_floor_and_score_highest(chain):
    """finetune.probe.keep_best: every periodic evaluation (and the last weights) is scored on the selection
    episodes by the reward's discriminator; the kept weights are those the rule picks from the logged
    scores, and the saved policy, graded on the same episodes again, reproduces the kept scores."""
    tmp = chain[0]
    cfg, result = in_store(tmp, ["style=energy", "finetune.probe.keep_best=true", "finetune.probe.task_floor=0.5",
                                 "profile.eval_every_frames=100", "finetune.total_frames=400", "seed=3"])
    (run,) = [r for r in runs_by_stage(client_for(tmp))["finetune"] if r.data.params.get("finetune.probe.keep_best") == "True"
              and r.data.params.get("finetune.probe.task_floor") == "0.5"]
    client = client_for(tmp)
    assert sorted(m.step for m in client.get_metric_history(run.info.run_id, "select/return")) == [0, 100, 200, 300, 400]
    check_kept_weights(client, run, cfg, result, floor=0.5)


@pytest.mark.long
def test_a_fine_tune_whose_weights_all_miss_the_floor_gives_the_base_back(chain):
    """keep_best at a floor of the base's whole return in both views, with a learning rate that wrecks the policy
    (1.0): no fine-tuned weights keep the floor, so the starting weights are kept (select/kept_frames 0) and the saved
    policy is the base's actor."""
    tmp = chain[0]
    cfg, result = in_store(tmp, ["style=smooth", "finetune.probe.keep_best=true", "finetune.probe.task_floor=1.0",
                                 "finetune.lr=1.0", "profile.eval_every_frames=100", "seed=5"])
    client = client_for(tmp)
    (run,) = [r for r in runs_by_stage(client)["finetune"] if r.data.params.get("finetune.probe.task_floor") == "1.0"
              and r.data.params.get("finetune.probe.keep_best") == "True"]
    assert check_kept_weights(client, run, cfg, result, floor=1.0) == 0 == result["metrics"]["select/kept_frames"]
    policy = load_checkpoint(result["policy"], "sac")["actor"]
    base = load_checkpoint(pretrain.ensure(cfg, "policy.pt"), "sac")["actor"]
    assert policy.keys() == base.keys() and all(torch.equal(policy[k], base[k]) for k in base)


def test_the_return_floor_multiplier_ascends_on_shortfalls_and_stays_in_its_bounds():
    from styleshot.reward.constraint import ReturnFloorMultiplier

    multiplier = ReturnFloorMultiplier(reference=100.0, floor=0.9, lr=2.0, max_multiplier=1.5)
    multiplier.observe([50.0])  # 0.4 short of the floor: λ = 2 · 0.4
    assert multiplier.value == pytest.approx(0.8) and multiplier.scale == pytest.approx(1 / 1.8)
    multiplier.observe([100.0, 100.0])  # 0.1 above, twice
    assert multiplier.value == pytest.approx(0.4) and multiplier.episodes == 3
    multiplier.observe([0.0, 0.0])  # λ_max
    assert multiplier.value == 1.5
    multiplier.observe([300.0])  # never below 0
    assert multiplier.value == 0.0 and multiplier.scale == 1.0


@pytest.mark.long
def test_a_task_constraint_divides_the_weight_the_loss_consumes_by_one_plus_its_multiplier(chain):
    """finetune.probe.task_constraint: the multiplier, logged per iteration after that batch's episodes, moves;
    every minibatch the loss reads is mixed with s_w(c) / (1 + λ_c); the reference is the base's mode
    return on episodes of its own."""
    from torchrl.objectives import SACLoss

    from styleshot.algos.common import evaluate_policy
    from styleshot.envs import make_env, max_episode_steps
    from styleshot.grading import load_policy
    from styleshot.reward.schedules import make_schedule
    from styleshot.stages.finetune import CONSTRAINT_SEED_OFFSET

    tmp = chain[0]
    with recording_rewards(SACLoss) as consumed:
        cfg, result = in_store(tmp, ["style=energy", "finetune.probe.task_constraint=true", "finetune.probe.task_floor=1.0",
                                     "finetune.probe.constraint_lr=0.5", "seed=5", "env.action_regime=policy"])
    (run,) = [r for r in runs_by_stage(client_for(tmp))["finetune"] if r.data.params.get("finetune.probe.task_constraint") == "True"]
    multiplier = history_of(tmp, run, "train/constraint_multiplier")
    weights = history_of(tmp, run, "train/style_weight")
    schedule = make_schedule(cfg.schedule, cfg.finetune.schedule_scale)
    iterations = np.arange(1, len(multiplier) + 1)
    assert weights == pytest.approx([schedule(c) / (1 + lam) for c, lam in zip(iterations, multiplier)], abs=1e-6)
    assert len(set(multiplier.round(6))) > 2 and (multiplier >= 0).all() and (multiplier <= cfg.finetune.probe.constraint_max).all()
    per_batch = cfg.finetune.frames_per_batch
    first = -(-cfg.finetune.learning_starts // per_batch)
    expected = [w for c, w in zip(iterations, weights) if c >= first for _ in range(per_batch)]
    assert mixing_weights(consumed) == pytest.approx(expected, abs=1e-4)
    env = make_env(cfg.env, seed=cfg.seed + CONSTRAINT_SEED_OFFSET, num_envs=1)
    base = load_policy(pretrain.ensure(cfg, "policy.pt"), cfg, env.action_spec_unbatched)
    again = evaluate_policy(base, env, cfg.finetune.probe.constraint_episodes, max_episode_steps(cfg.env))["eval/return"]
    assert run.data.metrics["constraint/base_return"] == pytest.approx(again, rel=1e-5)


def history_of(tmp, run, key):
    return np.array([m.value for m in sorted(client_for(tmp).get_metric_history(run.info.run_id, key), key=lambda m: m.step)])


@pytest.mark.long
def test_base_buffer_frames_start_the_buffer_with_the_bases_transitions_relabeled(chain):
    """finetune.base_buffer_frames: the fine-tune's buffer starts with the base's last transitions, from
    the first episode start among them, their env rewards summed over the fine-tune's n steps, and the
    style reward zero until each episode's window fills."""
    from tensordict import TensorDict

    tmp = chain[0]
    cfg, result = in_store(tmp, ["style=smooth", "finetune.base_buffer_frames=250", "finetune.probe.n_steps=3", "seed=11"])
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp)
        base = load_checkpoint(pretrain.ensure(cfg, "checkpoint.pt"))
    stored = TensorDict(base["buffer"], batch_size=[base["buffer_len"]])
    cut = base["buffer_len"] - 250
    start = cut + int(torch.nonzero(stored["next", "done"].reshape(-1)[cut:])[0]) + 1
    replayed = stored[start:]
    n = len(replayed)
    ft = load_checkpoint(result["checkpoint"])
    assert ft["buffer_len"] == n + cfg.finetune.total_frames
    kept = TensorDict(ft["buffer"], batch_size=[ft["buffer_len"]])[:n]
    assert torch.equal(kept["observation"], replayed["observation"]) and torch.equal(kept["action"], replayed["action"])
    r, gamma = replayed["next", "reward"].reshape(-1), cfg.algo.gamma
    assert kept["steps_to_next_obs"][0].item() == 3
    assert kept["next", "env_reward"][0].item() == pytest.approx((r[0] + gamma * r[1] + gamma ** 2 * r[2]).item(), rel=1e-5)
    assert torch.equal(kept["next", "observation"][0], replayed["next", "observation"][2])
    style = kept["next", "style_reward"].reshape(-1)
    window, episode = cfg.reward.window, cfg.profile.max_episode_steps  # the smoke episodes all last 60 steps
    position = torch.arange(n) % episode  # the replay starts at an episode's first step
    assert (style[position < window - 3] == 0).all() and (style[(position >= window - 1) & (position < episode - 2)] > 0).all()
    (run,) = [r for r in runs_by_stage(client_for(tmp))["finetune"] if r.data.params.get("finetune.base_buffer_frames") == "250"]
    assert run.data.metrics["base_buffer/frames"] == n


@pytest.mark.long
def test_the_replayed_transitions_can_keep_a_td0_target_while_fresh_frames_take_n_steps(chain):
    """finetune.probe.base_buffer_n_steps=1 with finetune.probe.n_steps=3: the base's replayed transitions are
    one-step (their actions are another policy's), the fine-tune's own collected frames three-step."""
    from tensordict import TensorDict

    cfg, result = in_store(chain[0], ["style=smooth", "finetune.base_buffer_frames=250", "finetune.probe.n_steps=3",
                                      "finetune.probe.base_buffer_n_steps=1", "seed=12"])
    ft = load_checkpoint(result["checkpoint"])
    buffer = TensorDict(ft["buffer"], batch_size=[ft["buffer_len"]])
    n = ft["buffer_len"] - cfg.finetune.total_frames
    assert 0 < n <= 250
    assert (buffer["steps_to_next_obs"][:n] == 1).all()
    assert buffer["steps_to_next_obs"][n:].max().item() == 3


def test_a_base_buffer_that_cannot_be_replayed_gets_one_sentence():
    """finetune.base_buffer_frames on a base checkpoint without a buffer, or on a cut holding no whole
    episode, is refused by name before training."""
    from tensordict import TensorDict

    from styleshot.reward.transform import StyleReward
    from styleshot.stages.finetune import base_replay

    transform = StyleReward(lambda obs, act: torch.full((obs.shape[0], 4), 0.25), [1, 0, 0, 0], window=4)
    with pytest.raises(StyleshotError, match="the base checkpoint holds none"):
        base_replay({"buffer": {}, "buffer_len": 0}, 100, transform, 1, 0.99)
    steps = TensorDict({"observation": torch.zeros(10, 3), "action": torch.zeros(10, 2),
                        "next": {"reward": torch.ones(10, 1), "done": torch.zeros(10, 1, dtype=torch.bool)}}, [10])
    with pytest.raises(StyleshotError, match="holds no whole episode of the base's buffer"):
        base_replay({"buffer": steps.to_dict(), "buffer_len": 10}, 5, transform, 1, 0.99)
    replayed = base_replay({"buffer": steps.to_dict(), "buffer_len": 10}, 10, transform, 1, 0.99)
    style = replayed["next", "style_reward"].reshape(-1)  # ẑ uniform against a one-hot target: α cos² = 0.4 × 0.25
    assert len(replayed) == 10 and (style[:3] == 0).all() and style[3:].tolist() == pytest.approx([0.1] * 7)


def test_the_style_reward_rises_over_a_smoke_fine_tune(chain):
    """A learning test: 2,000 frames toward smooth at a constant weight, α = 20 so the style reward
    outweighs the env's, against its control, the same fine-tune at weight 0: in the last fifth the
    style reward must be well above the control's, and the policy's ẑ (reward discriminator) above
    the base's. The target follows the smoke chain's experts: with issue 38's posture expert (twice the budget)
    smooth rose 3.0× its control (posture 1.4×; speed, the target before it, 0.88×). The control, not the first
    fifth, is the baseline: the first fifth already learns, and how much depends on the CPU's float
    kernels (on the Intel VM an energy run rose 1.8×, on an AMD EPYC 1.05×). It trains at the SAC rates
    it was measured with (`finetune.lr=null`): the Hopper default 1e-4 protects a hopping base's task and
    moves a smoke base too little in 2,000 frames."""
    tmp = chain[0]
    last_fifth = {}
    for weight in (1.0, 0.0):
        in_store(tmp, ["style=smooth", "schedule=constant", f"schedule.w={weight}", "reward.alpha=20",
                       "finetune.total_frames=2000", "seed=42", "finetune.lr=null"])
        (run,) = [r for r in runs_by_stage(client_for(tmp))["finetune"]
                  if r.data.params.get("style.name") == "smooth" and r.data.params.get("reward.alpha") == "20.0"
                  and r.data.params.get("schedule.w") == str(weight)]
        style = history_of(tmp, run, "train/style_reward")
        last_fifth[weight] = style[-(len(style) // 5):].mean()
        if weight == 1.0:
            m = run.data.metrics
            assert m["eval/reward_disc/style_cos"] > m["eval/base/reward_disc/style_cos"] + 0.05  # the policy, not the noise
    assert last_fifth[1.0] > 1.3 * last_fifth[0.0]


@pytest.mark.long
def test_a_ppo_fine_tune_of_the_sac_base_starts_from_its_actor_and_fits_its_critic_first(chain, monkeypatch):
    """finetune.algo=ppo: PPO (GAE) from the SAC base's actor, ReLU layers and all, a fresh critic that
    the first critic_warmup_frames' batches train alone; graded like any fine-tune, and its policy.pt
    reloads as the same actor."""
    import styleshot.algos.ppo as ppo
    from styleshot.algos.registry import load_actor

    tmp = chain[0]
    loaded, actor_steps = [], []
    real_load, real_losses = ppo.load_actor_weights, ppo.ppo_losses

    def recording_load(loss, init_state):
        real_load(loss, init_state)
        loaded.append({k: v.clone() for k, v in loss.state_dict().items() if k.startswith("actor_network_params.")})

    monkeypatch.setattr(ppo, "load_actor_weights", recording_load)
    monkeypatch.setattr(ppo, "ppo_losses", lambda td: actor_steps.append(1) or real_losses(td))
    cfg, result = in_store(tmp, ["style=smooth", "finetune.algo=ppo", "finetune.critic_warmup_frames=128", "seed=11"])
    base = load_checkpoint(pretrain.ensure(cfg, "checkpoint.pt"))["loss"]
    assert loaded and all(torch.equal(v, base[k]) for k, v in loaded[0].items())
    batches = cfg.profile.finetune.ppo.total_frames // cfg.profile.finetune.ppo.frames_per_batch  # 16 of 64
    assert len(actor_steps) == (batches - 2) * 10  # frames 64 and 128: the critic alone; 10 epochs of one minibatch
    final = result["final"]
    assert 0 < final["eval/style_cos"] <= 1 and "eval/base/style_cos" in final
    # The base's algorithm stays SAC (the prerequisites are the SAC chain's); algo=ppo would mean a PPO base.
    (run,) = [r for r in runs_by_stage(client_for(tmp))["finetune"]
              if r.data.params.get("finetune.algo") == "ppo" and r.data.params.get("algo.name") == "sac"]
    assert run.data.params["finetune.total_frames"] == str(cfg.profile.finetune.ppo.total_frames)
    actor = load_actor(result["policy"], result["actor"].spec["action"])
    obs = torch.randn(5, 11)
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = TensorDict({"observation": obs}, [5])
        assert torch.equal(actor(td.clone())["action"], result["actor"](td.clone())["action"])


def test_graded_runs_hold_a_rollout_gif_with_the_graders_style_bars(mix_0011, chain):
    """The fine-tune's and every expert's run log media/rollout.gif: a decodable animation of distinct
    frames; the fine-tune's has ẑ bars once the 40-step window fills (smoke: 60 steps, every 6th)."""
    tmp, cfg, _, run, _ = mix_0011
    client = client_for(tmp)
    frames = gif_frames(client.download_artifacts(run.info.run_id, "media/rollout.gif", str(tmp)))
    assert len(frames) >= 7 and len({f.tobytes() for f in frames}) > 1
    rows = [y for k in range(4) for y in range(4 + 11 * k, 13 + 11 * k)]  # the four bars, their labels aside
    bars = lambda f: f[rows, 4:49].reshape(-1, 3).astype(int)  # noqa: E731
    coloured = lambda f: (np.abs(bars(f) - 235).sum(-1) > 60).any()  # noqa: E731 - anything but the empty grey
    assert not any(coloured(f) for f in frames[:7])  # steps 0..36: the first window has not filled
    assert all(coloured(f) for f in frames[7:])  # steps 42..54: ẑ drawn
    for expert in runs_by_stage(client)["experts"]:
        expert_frames = gif_frames(client.download_artifacts(expert.info.run_id, "media/rollout.gif", str(tmp)))
        assert len({f.tobytes() for f in expert_frames}) > 1


@pytest.mark.long
def test_profile_video_false_logs_no_media(chain):
    tmp = chain[0]
    policy = experts.ensure(compose_cfg(["stage=finetune", *SMOKE, *store_overrides(tmp)]), "speed")
    in_store(tmp, ["stage=evaluate", f"evaluate.policy={policy}", "style=speed", "profile.video=false", "seed=21"])
    in_store(tmp, ["stage=evaluate", f"evaluate.policy={policy}", "style=speed", "seed=22"])
    client = client_for(tmp)
    media = {r.data.params["seed"]: [a.path for a in client.list_artifacts(r.info.run_id, "media")]
             for r in runs_by_stage(client)["evaluate"] if r.data.params["seed"] in ("21", "22")}
    assert media == {"21": [], "22": ["media/rollout.gif"]}


def test_demo_show_replays_a_demo_file_as_a_gif_and_a_strip(tmp_path):
    import gymnasium as gym

    from styleshot.demo import main

    env = gym.make("Hopper-v5")
    obs, _ = env.reset(seed=0)
    observations, actions = [], []
    for _ in range(30):
        action = np.zeros(3, dtype=np.float32)
        observations.append(obs)
        actions.append(action)
        obs, *_ = env.step(action)
    observations = np.array(observations)
    observations[:, 5] = 40.0  # a forward velocity that carries it 9 m from the start: the camera must follow
    np.savez(tmp_path / "demo.npz", observations=observations, actions=np.array(actions))
    assert main(["show", str(tmp_path / "demo.npz"), "--out", str(tmp_path / "demo.gif"), "--every", "3",
                 "--strip", str(tmp_path / "strip.png"), "env=hopper"]) == 0  # an override after the options
    frames = gif_frames(tmp_path / "demo.gif")
    assert len(frames) == 10 and len({f.tobytes() for f in frames}) > 1  # a hopper falling from its start
    brown = [((f[..., 0].astype(int) > f[..., 1] + 40) & (f[..., 1] > f[..., 2])).sum() for f in frames]
    assert min(brown) > 100, brown  # the hopper is in every frame
    from PIL import Image

    assert Image.open(tmp_path / "strip.png").size == (6 * 240 + 5 * 4, 180)  # six frames, 4-pixel gaps
    assert main(["show", str(tmp_path / "demo.npz"), "--out", str(tmp_path / "demo.mp4")]) == 2
    assert not (tmp_path / "demo.mp4").exists()
    assert main(["show", str(tmp_path / "demo.npz"), "--out", str(tmp_path / "demo.gif" / "x.gif")]) == 2  # under a file


def test_an_anchored_fine_tune_fits_the_targets_held_out_pairs_better_than_the_papers(chain):
    """finetune/method=anchored: the same smoke fine-tune toward smooth as the paper's (seed, frames, reward), with
    the smooth expert's train-split pairs in the actor's loss. Its policy gives the expert's held-out (val) pairs a
    higher likelihood than the paper fine-tune's does, by a wide margin; the Q filter keeps a share of the pairs
    strictly between 0 and 1 (it tells them apart); the floor's reference is the base's own mode return."""
    from styleshot.algos.bc import action_nll
    from styleshot.stages.targets import expert_pairs

    tmp = chain[0]
    nll, runs = {}, {}
    for method in ("paper", "anchored"):
        cfg, result = in_store(tmp, ["style=smooth", f"finetune/method={method}", "finetune.total_frames=1000", "seed=43"])
        with pytest.MonkeyPatch.context() as mp:
            mp.chdir(tmp)
            obs, act = expert_pairs(cfg, "smooth", "val")
        nll[method] = action_nll(result["actor"], obs, act, result["actor"].spec["action"])
        (runs[method],) = [r for r in runs_by_stage(client_for(tmp))["finetune"] if r.data.params.get("style.name") == "smooth"
                           and r.data.params.get("finetune.method.name") == method and r.data.params.get("seed") == "43"]
    assert nll["anchored"] < nll["paper"] - 0.5, nll
    m = runs["anchored"].data.metrics
    assert 0 < m["train/anchor_q_filter_share"] < 1 and m["anchor/share_smooth"] == 1.0 and m["anchor/pairs"] > 0
    assert m["constraint/base_return"] > 0 and "train/anchor_multiplier" in m
    assert not any(k.startswith("train/anchor") for k in runs["paper"].data.metrics)


@pytest.mark.long
def test_an_adversarial_fine_tune_trains_its_discriminator_online_and_pays_every_minibatch_by_it(chain, monkeypatch):
    """finetune/method=adversarial: D learns the smooth expert's windows apart from the policy's (its mean score on the
    target's side well above the policy's), every SAC minibatch, the replayed base transitions' included, is paid by
    the current D from its stored window features, and the env reward is scaled to its running mean |r|."""
    from styleshot.reward.amp import FEATURES_KEY, AdversarialStyleReward

    relabeled = []
    real_relabel = AdversarialStyleReward.relabel

    def recording(self, sample):
        relabeled.append(sample["next", FEATURES_KEY].abs().sum(-1).gt(0).float().mean().item())
        real_relabel(self, sample)

    monkeypatch.setattr(AdversarialStyleReward, "relabel", recording)
    tmp = chain[0]
    in_store(tmp, ["style=smooth", "finetune/method=adversarial", "finetune.total_frames=1000", "finetune.base_buffer_frames=300",
                   "seed=44"])
    (run,) = [r for r in runs_by_stage(client_for(tmp))["finetune"] if r.data.params.get("finetune.method.name") == "adversarial"
              and r.data.params.get("seed") == "44"]
    m = run.data.metrics
    assert m["train/adversarial_d_target"] > m["train/adversarial_d_policy"] + 0.5, m
    assert m["adversarial/target_windows"] > 0 and m["constraint/base_return"] > 0 and m["train/style_scale"] != 1.0
    assert len(relabeled) == 920 and max(relabeled) > 0.2  # one per update: 20 a batch from the batch that reaches 100 frames; smoke episodes are short
