"""The Overcooked chain at smoke: base PPO team → the four partner styles' dataset → discriminator."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import CONF, SMOKE, check_kept_weights, client_for, compose_cfg, gif_frames, recording_rewards, runs_by_stage, store_overrides
from styleshot.data import read_dataset
from styleshot.envs.overcooked import FIELD, RECORD_FIELDS
from styleshot.run import dispatch

STYLES = ["selfish", "cooperative", "enjoyable", "efficient"]


@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("overcooked")
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp)
        mp.setenv("STYLESHOT_LAUNCH_DIR", str(tmp))
        mp.setenv("STYLESHOT_CACHE", str(tmp / "cache"))
        cfg = compose_cfg(["stage=discriminator", "env=overcooked", "algo=ppo", *SMOKE, "env.horizon=100",
                           "algo.total_frames=1600", "profile.trajectories_per_style=12", *store_overrides(tmp)])
        dispatch(cfg)
    return tmp, cfg, runs_by_stage(client_for(tmp))


def test_the_dataset_holds_player_0s_records_for_each_partner_style(chain):
    tmp, cfg, runs = chain
    (collect,) = runs["collect"]
    path = client_for(tmp).download_artifacts(collect.info.run_id, "dataset.h5", str(tmp))
    data = read_dataset(path, env="overcooked", styles=STYLES)
    assert data.obs_dim == len(RECORD_FIELDS) and data.act_dim == 1
    assert np.bincount(data.labels).tolist() == [cfg.profile.trajectories_per_style] * 4
    assert all(len(t) == 100 and t.truncated[-1] and not t.truncated[:-1].any() for t in data.trajectories)
    actions = np.concatenate([t.actions[:, 0] for t in data.trajectories])
    assert set(np.unique(actions)) <= set(range(6)) and len(np.unique(actions)) == 6
    partner = np.concatenate([t.observations[:, [FIELD["partner_x"], FIELD["partner_y"]]] for t in data.trajectories])
    assert len(np.unique(partner, axis=0)) > 2  # the base team's player 1 moves about


def test_the_discriminator_tells_the_partner_styles_apart_well_above_chance(chain):
    _, _, runs = chain
    (disc,) = [r for r in runs["discriminator"] if r.data.metrics.get("test/macro_f1") is not None][:1]
    assert disc.data.metrics["test/macro_f1"] > 0.5  # chance is 0.25 (measured: 0.80)
    assert disc.data.metrics["train/accuracy"] > 0.8


@pytest.mark.parametrize("scoring", ["step", "batch"])
def test_style_reward_scores_player_0_from_its_records_as_the_dataset_pairs_them(chain, scoring):
    import torch

    from styleshot.envs import make_env
    from styleshot.reward.transform import StyleReward
    from styleshot.stages import discriminator

    tmp, cfg, _ = chain
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp)
        mp.setenv("STYLESHOT_CACHE", str(tmp / "cache"))
        disc = discriminator.ensure(cfg)  # the chain's GB, from the store
        reward = StyleReward(disc.embed, [0.0, 1.0, 0.0, 0.0], window=40, scoring=scoring, agent=0,
                             obs_after_step=True, in_keys=(("player", "info", "record"), ("player", "action")),
                             reward_key=("player", "reward"))
        env = make_env(cfg.env, seed=0, num_envs=1, style_reward=reward)  # one game, as the fine-tune plays
    torch.manual_seed(0)
    td = env.rollout(100)
    if scoring == "batch":
        reward.score_batch(td)
    z = td["next", "style_vector"]
    assert (z[:39] == 0).all() and torch.allclose(z[39:].sum(-1), torch.ones(61))
    records, actions = td["next", "player", "info", "record"][:, 0], td["player", "action"][:, 0, None].float()
    expected = disc.embed(records.unfold(0, 40, 1).movedim(-1, 1), actions.unfold(0, 40, 1).movedim(-1, 1))
    assert torch.allclose(z[39:], expected, atol=1e-6)  # (record after a_t, a_t), as the dataset stores them
    style, env_r = td["next", "style_reward"][:, 0], td["next", "env_reward"][:, 0]
    both = td["next", "player", "info", "record"]
    team = both[..., FIELD["sparse_reward"]].sum(-1) + cfg.env.shaping_factor * both[..., FIELD["shaped_reward"]].sum(-1)
    assert torch.equal(env_r, team) and (style[39:] > 0).all()
    assert torch.equal(td["next", "player", "reward"][:, 0, 0], env_r)  # the transform leaves the env's reward
    assert torch.equal(td["next", "player", "reward"][:, 1, 0], team)  # the partner's does not


FINETUNE = ["env=overcooked", "algo=ppo", "style=cooperative", *SMOKE, "env.horizon=100", "algo.total_frames=1600",
            "profile.trajectories_per_style=12"]


def in_chain(tmp, overrides):
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp)
        mp.setenv("STYLESHOT_LAUNCH_DIR", str(tmp))
        mp.setenv("STYLESHOT_CACHE", str(tmp / "cache"))
        cfg = compose_cfg([*overrides, *store_overrides(tmp)])
        return cfg, dispatch(cfg)


@pytest.fixture(scope="module")
def team_finetune(chain):
    from styleshot.algos.checkpoint import load_checkpoint
    from styleshot.stages import pretrain

    from torchrl.objectives.value import GAE

    tmp = chain[0]
    with recording_rewards(GAE, ("next", "player", "reward")) as consumed:
        ft_cfg, result = in_chain(tmp, ["stage=finetune", *FINETUNE])
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp)
        mp.setenv("STYLESHOT_CACHE", str(tmp / "cache"))
        base = load_checkpoint(pretrain.ensure(ft_cfg), "ppo")
    (run,) = runs_by_stage(client_for(tmp))["finetune"]
    return tmp, result, run, base, consumed


def test_a_smoke_fine_tune_trains_player_0_toward_a_partner_style_and_leaves_the_partner(team_finetune):
    import torch

    from styleshot.algos.checkpoint import load_checkpoint

    tmp, result, run, base, consumed = team_finetune
    weights = sorted(client_for(tmp).get_metric_history(run.info.run_id, "train/style_weight"), key=lambda m: m.step)
    assert len(weights) == 20 and weights[0].value == pytest.approx(0.1) and weights[-1].value == pytest.approx(1.0)
    policy = load_checkpoint(result["policy"], "ppo")
    assert policy["share_params"] is False and base["share_params"] is True
    for key, shared in base["actor"].items():
        if key.endswith("weight"):
            assert torch.equal(policy["actor"][key][1], shared)  # the partner is still the base team's chef
            assert not torch.equal(policy["actor"][key][0], shared)  # player 0 learned
    m = run.data.metrics
    assert {"eval/top1_accuracy", "eval/reward_disc/style_cos", "eval/base/style_cos"} <= set(m)
    # GAE reads player 0's reward as env + s_w(c) · style (Eq. 3); the partner's stays the team's reward.
    assert len(consumed) == len(weights)
    for td, weight in zip(consumed, weights):
        team, env_r, style = td["next", "player", "reward"], td["next", "env_reward"], td["next", "style_reward"]
        assert torch.allclose(team[..., 0, :], env_r + weight.value * style, atol=1e-6)
        assert torch.equal(team[..., 1, :], env_r)
    assert any((td["next", "style_reward"] > 0).any() for td in consumed)
    assert m["eval/style_cos"] > m["eval/base/style_cos"] + 0.1  # measured: 0.434 against 0.312


@pytest.mark.parametrize("recipe", ["table3_style_weight", "table4_lr"])
def test_the_table_3_and_4_recipes_pin_overcooked_and_their_sweep(recipe):
    from omegaconf import OmegaConf

    cfg = compose_cfg([f"experiment={recipe}", "profile=quick"])
    assert (cfg.env.name, cfg.algo.name, cfg.style.name, cfg.stage) == ("overcooked", "ppo", "enjoyable", "finetune")
    assert cfg.finetune.total_frames == cfg.profile.finetune.overcooked_ppo.total_frames
    sweep = OmegaConf.load(CONF / "experiment" / f"{recipe}.yaml").hydra.sweeper.params
    assert sweep.seed == "42,56,73" and (sweep.get("schedule.w") == "0.2,0.6,1.0" or sweep.get("finetune.lr") == "1e-4,5e-5,1e-6")


def cells(line: str) -> list[str]:
    """A markdown table row's cells, stripped."""
    return [c.strip() for c in line.strip().strip("|").split("|")]


def test_the_report_renders_tables_3_and_4_beside_the_papers_rows(tmp_path):
    """The report's layout, on a real MLflow store holding runs with these params and metrics."""
    from mlflow.tracking import MlflowClient

    from styleshot import report

    client = MlflowClient(tracking_uri=f"sqlite:///{tmp_path}/mlflow.db")
    exp = client.create_experiment("t")
    for key, values in (("schedule.w", ["0.2", "0.6", "1.0"]), ("finetune.lr", ["0.0001", "5e-05", "1e-06"])):
        parents = {seed: client.create_run(exp, tags={"styleshot.sweep": "true"}) for seed in ("42", "56")}  # a sweep per seed
        for k, value in enumerate(values):
            for seed, parent in parents.items():
                run = client.create_run(exp, tags={"mlflow.parentRunId": parent.info.run_id, "styleshot.stage": "finetune"})
                for name, v in {"env.name": "overcooked", key: value, "seed": seed, "style.name": "enjoyable"}.items():
                    client.log_param(run.info.run_id, name, v)
                metrics = {"eval/return": 100.0 + 10 * k + int(seed == "56") * 20, "eval/base/return": 90.0,
                           "eval/style_cos": 0.9, "eval/base/style_cos": 0.5, "eval/top1_accuracy": 0.5 + 0.1 * k,
                           "eval/success_rate": 0.75, "train/convergence_round": 100.0 + k,
                           **{f"eval/style_vector_{s}": v for s, v in zip(STYLES, [0.1, 0.1, 0.7, 0.1])}}
                for name, v in metrics.items():
                    client.log_metric(run.info.run_id, name, v)
                client.set_terminated(run.info.run_id)
        for parent in parents.values():
            client.set_terminated(parent.info.run_id)
        out = tmp_path / f"{key}.md"
        ids = ",".join(p.info.run_id for p in parents.values())
        assert report.main([f"tracking.uri=sqlite:///{tmp_path}/mlflow.db", f"sweep={ids}", "--out", str(out)]) == 0
        text = out.read_text()
        assert text.startswith("Sweeps ") and ", 6 runs, mean ± std over seeds" in text.splitlines()[0]
        if key == "schedule.w":
            section = text.split("### Table 3 (Overcooked, constant style weight), beside the paper's")[1]
            row = next(cells(l) for l in section.splitlines() if l.startswith("| 0.6 "))
            # 14.14: the sample std of [110, 130] (the population std would be 10.00)
            assert row == ["0.6", "42,56", "2", "120.0", "14.14", "[0.10, 0.10, 0.70, 0.10]", "0.6 ± 0", "169.5", "16.12",
                           "[0.02, 0.02, 0.22, 0.66]", "0.15"]
        else:
            section = text.split("### Table 4 (Overcooked, learning rate), beside the paper's")[1]
            rows = [cells(l) for l in section.splitlines() if l.startswith("| ") and l[2].isdigit()]
            assert [r[0] for r in rows] == ["0.0001", "5e-05", "1e-06"]
            assert rows[1][1:] == ["42,56", "2", "75 ± 0", "120.0", "101 ± 0", "98.0", "189.5", "170"]


def test_the_report_shows_where_each_target_styles_vector_peaks(tmp_path):
    from mlflow.tracking import MlflowClient

    from styleshot import report

    client = MlflowClient(tracking_uri=f"sqlite:///{tmp_path}/mlflow.db")
    exp = client.create_experiment("t")
    parent = client.create_run(exp, tags={"styleshot.sweep": "true"})
    peaks = {("selfish", "0.2"): [0.7, 0.1, 0.1, 0.1], ("cooperative", "0.2"): [0.1, 0.2, 0.3, 0.4],  # misses
             ("selfish", "1.0"): [0.1, 0.2, 0.3, 0.4]}  # a second weight: its own row
    for (style, weight), vector in peaks.items():
        run = client.create_run(exp, tags={"mlflow.parentRunId": parent.info.run_id, "styleshot.stage": "finetune"})
        for name, v in {"env.name": "overcooked", "style.name": style, "schedule.w": weight, "seed": "42"}.items():
            client.log_param(run.info.run_id, name, v)
        metrics = {"eval/return": 120.0, "eval/base/return": 200.0, "eval/style_cos": 0.9, "eval/base/style_cos": 0.5,
                   "eval/top1_accuracy": vector[STYLES.index(style)], "eval/base/top1_accuracy": 0.0,
                   **{f"eval/style_vector_{s}": v for s, v in zip(STYLES, vector)},
                   **{f"eval/base/style_vector_{s}": 0.25 for s in STYLES}}
        for name, v in metrics.items():
            client.log_metric(run.info.run_id, name, v)
        client.set_terminated(run.info.run_id)
    client.set_terminated(parent.info.run_id)
    out = tmp_path / "styles.md"
    assert report.main([f"tracking.uri=sqlite:///{tmp_path}/mlflow.db", f"sweep={parent.info.run_id}", "--out", str(out)]) == 0
    section = out.read_text().split("### Overcooked: per target partner style (evaluation discriminator)")[1]
    rows = [cells(l) for l in section.splitlines() if l.startswith("| selfish") or l.startswith("| cooperative")]
    assert cells(section.split("\n\n")[2].splitlines()[0])[:4] == ["target", "schedule.w", "seeds", "n"]
    assert rows == [["selfish", "0.2", "42", "1", "[0.70, 0.10, 0.10, 0.10]", "yes", "[0.25, 0.25, 0.25, 0.25]", "0.7 ± 0 (0 ± 0)", "120.0", "200.0", "0.60"],
                    ["selfish", "1.0", "42", "1", "[0.10, 0.20, 0.30, 0.40]", "no", "[0.25, 0.25, 0.25, 0.25]", "0.1 ± 0 (0 ± 0)", "120.0", "200.0", "0.60"],
                    ["cooperative", "0.2", "42", "1", "[0.10, 0.20, 0.30, 0.40]", "no", "[0.25, 0.25, 0.25, 0.25]", "0.2 ± 0 (0 ± 0)", "120.0", "200.0", "0.60"]]


def test_the_convergence_round_is_where_the_moving_average_nears_its_best():
    from styleshot.stages.finetune import convergence_round

    assert convergence_round([0.0] * 10 + [1.0] * 30) == 20  # the first 10-iteration window of ones ends at 20
    assert convergence_round([1.0] * 5) is None  # shorter than the window


def test_a_one_shot_demo_of_a_partner_style_infers_its_target(chain, tmp_path):
    from styleshot.demo import main as demo_main
    from styleshot.stages import discriminator, pretrain
    from styleshot.styles import target_vector

    tmp, cfg, _ = chain
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp)
        mp.setenv("STYLESHOT_LAUNCH_DIR", str(tmp))
        mp.setenv("STYLESHOT_CACHE", str(tmp / "cache"))
        team = pretrain.ensure(cfg)
        out = tmp_path / "selfish.h5"
        assert demo_main(["record", "--policy", str(team), "--out", str(out), "--style", "selfish", "--seed", "3",
                          "env=overcooked", "env.horizon=100"]) == 0
        demo_cfg = compose_cfg(["stage=finetune", "env=overcooked", "algo=ppo", "style=demo", f"style.demo={out}",
                                *SMOKE, "env.horizon=100", "algo.total_frames=1600", "profile.trajectories_per_style=12",
                                *store_overrides(tmp)])
        target, info = target_vector(demo_cfg, discriminator.ensure(demo_cfg))
    assert int(np.argmax(target)) == STYLES.index("selfish") and info["demo/windows"] == 61
    assert demo_main(["record", "--policy", str(team), "--out", str(tmp_path / "x.h5"), "env=overcooked"]) == 2
    # The demo drawn on the layout's grid: a GIF of its steps and a strip of 6 frames, in which the chefs move.
    from PIL import Image

    assert demo_main(["show", str(out), "--out", str(tmp_path / "selfish.gif"), "--every", "5",
                      "--strip", str(tmp_path / "strip.png"), "env=overcooked"]) == 0
    frames = gif_frames(tmp_path / "selfish.gif")
    assert len({f.tobytes() for f in frames}) > 1 and len(frames) <= 20  # 100 steps, every 5th (GIF merges repeats)
    strip = np.asarray(Image.open(tmp_path / "strip.png").convert("RGB"))
    width = (strip.shape[1] + 4) // 6  # six frames with a 4-pixel gap between them
    cells = [strip[:, k * width:k * width + width - 4] for k in range(6)]
    assert all(c.shape == cells[0].shape for c in cells) and len({c.tobytes() for c in cells}) > 1


@pytest.mark.long
def test_a_team_fine_tune_keeps_its_best_weights_as_sacs_does(chain):
    """finetune.probe.keep_best on PPO (player 0's fine-tune): every periodic evaluation and the last weights are scored
    on the selection games by the reward's discriminator, the kept weights are the rule's pick (a floor of 0: the
    highest cos), and the saved team reproduces their scores; the checkpoint holds the choice for a resume."""
    from styleshot.algos.checkpoint import load_checkpoint

    tmp = chain[0]
    cfg, result = in_chain(tmp, ["stage=finetune", *FINETUNE, "finetune.probe.keep_best=true", "finetune.probe.task_floor=0",
                                 "profile.eval_every_frames=1000", "seed=3"])
    client = client_for(tmp)
    (run,) = [r for r in runs_by_stage(client)["finetune"] if r.data.params.get("finetune.probe.keep_best") == "True"]
    assert sorted(m.step for m in client.get_metric_history(run.info.run_id, "select/return")) == [0, 1000, 2000, 3000, 4000]
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("STYLESHOT_CACHE", str(tmp / "cache"))
        kept = check_kept_weights(client, run, cfg, result, floor=0.0)
    assert kept < 4000  # measured at seed 3: an earlier evaluation wins, so the last weights were put back
    assert load_checkpoint(result["checkpoint"], "ppo")["best"]["frames"] == kept


def test_stage_evaluate_grades_a_team_checkpoint_like_the_fine_tune(team_finetune):
    tmp, result, run, _, _ = team_finetune
    _, metrics = in_chain(tmp, ["stage=evaluate", f"evaluate.policy={result['policy']}", *FINETUNE])
    for key in ("eval/return", "eval/success_rate", "eval/style_cos", "eval/top1_accuracy"):
        assert metrics[key] == pytest.approx(run.data.metrics[key], abs=1e-6), key  # the same graded games


def test_the_fine_tunes_run_holds_a_grid_drawing_of_a_game(team_finetune):
    """media/rollout.gif: the game drawn from player 0's records, frames that change as the chefs move."""
    import numpy as np
    from PIL import Image, ImageSequence

    tmp, _, run, _, _ = team_finetune
    path = client_for(tmp).download_artifacts(run.info.run_id, "media/rollout.gif", str(tmp))
    with Image.open(path) as im:
        frames = [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(im)]
    assert len(frames) == 10 and len({f.tobytes() for f in frames}) > 1  # smoke: 60 steps, every 6th
    blue = [((f[..., 2] > 150) & (f[..., 0] < 80)).sum() for f in frames]  # player 0's disc
    assert min(blue) > 100


def test_the_fine_tuned_team_is_its_runs_mlflow_model_that_acts_as_its_actor(team_finetune):
    """A team's policy as an MLflow Model: `predict` takes [games, chefs, features] and returns each chef's
    deterministic action, the actor's own."""
    import mlflow
    import numpy as np
    import torch
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from styleshot.algos.ppo import load_team_actor
    from styleshot.envs import make_env

    tmp, result, run, _, _ = team_finetune
    mlflow.set_tracking_uri(f"sqlite:///{tmp}/mlruns/mlflow.db")
    model = mlflow.pyfunc.load_model(client_for(tmp).get_run(run.info.run_id).data.tags["styleshot.model_uri"])
    cfg = compose_cfg(["env=overcooked", "algo=ppo", *SMOKE, "env.horizon=100"])
    env = make_env(cfg.env, seed=0, num_envs=1)
    actor = load_team_actor(result["policy"], env)
    key = actor.in_keys[0]
    shape = env.observation_spec_unbatched[key].shape
    obs = env.rollout(30)[key].reshape(-1, *shape)  # states of a game, random moves
    env.close()
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        expected = actor(TensorDict({key: obs}, batch_size=obs.shape[:1]))[(*key[:-1], "action")].numpy()
    actions = model.predict(obs.numpy())
    assert actions.shape[:2] == (30, shape[0]) and np.array_equal(actions, expected)
    assert len(np.unique(obs.numpy(), axis=0)) > 1  # the states differ
