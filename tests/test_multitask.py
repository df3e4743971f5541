"""The multi-task style-conditioned policy (stages.multitask): its per-episode targets, the observation that
names them, the reward toward each episode's own target, a start that is the base, and the zero-shot grade."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from conftest import SMOKE, client_for, compose_cfg, runs_by_stage, store_overrides
from styleshot.reward.conditioned import ConditionedStyleReward, FixedTarget, TargetDraws, named_targets
from styleshot.reward.transform import OBSERVATION_STYLE
from styleshot.run import dispatch

STYLES = ["smooth", "energy", "posture", "speed"]


def test_targets_are_named_at_the_named_share_and_dirichlet_otherwise():
    named = named_targets(STYLES)
    assert len(named) == 4 + 6 and torch.allclose(named.norm(dim=-1), torch.ones(10))
    draws = TargetDraws(STYLES, named_share=0.5, seed=0)(4000)
    assert torch.allclose(draws.norm(dim=-1), torch.ones(4000), atol=1e-5) and (draws >= 0).all()
    is_named = (torch.cdist(draws, named) < 1e-6).any(-1)
    assert 0.46 < is_named.float().mean() < 0.54
    assert len({tuple(np.round(v, 6)) for v in draws[~is_named].tolist()}) == int((~is_named).sum())  # continuous draws
    assert torch.equal(TargetDraws(STYLES, 0.5, seed=3)(5), TargetDraws(STYLES, 0.5, seed=3)(5))


@pytest.fixture(scope="module")
def smoke_cfg(chain):
    tmp = chain[0]
    return tmp, compose_cfg(["stage=baseline", "baseline=multitask", "style=mix_0011", *SMOKE, *store_overrides(tmp)])


def conditioned_rollout(cfg, reward_disc, draws, steps: int):
    from styleshot.envs import make_env

    transform = ConditionedStyleReward(reward_disc.embed, draws, cfg.reward.window, cfg.reward.alpha)
    env = make_env(cfg.env, seed=0, num_envs=1, style_reward=transform)
    td = env.rollout(steps, break_when_any_done=False)
    env.close()
    return transform, td


@pytest.mark.long
def test_each_episode_names_its_own_target_and_is_paid_against_it(smoke_cfg):
    from styleshot.stages import discriminator

    tmp, cfg = smoke_cfg
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp)
        reward_disc = discriminator.ensure(cfg)
    transform, td = conditioned_rollout(cfg, reward_disc, TargetDraws(STYLES, 0.5, seed=1), 150)  # smoke: 60-step episodes
    z = td[OBSERVATION_STYLE][..., -4:].reshape(-1, 4)
    assert torch.equal(td[OBSERVATION_STYLE][..., :-4], td["observation"])
    episode = torch.cumsum(td["next", "done"].reshape(-1).long(), 0) - td["next", "done"].reshape(-1).long()
    for k in range(3):
        assert torch.equal(z[episode == k], z[episode == k][:1].expand(int((episode == k).sum()), -1))  # one z an episode
    assert not torch.equal(z[episode == 0][0], z[episode == 1][0])
    transform.score_batch(td)
    style, z_hat = td["next", "style_reward"].reshape(-1), td["next", "style_vector"].reshape(-1, 4)
    full = td["next", "step_count"].reshape(-1) >= cfg.reward.window
    expected = cfg.reward.alpha * torch.nn.functional.cosine_similarity(z_hat, z, dim=-1).square()
    assert full.any() and torch.allclose(style[full], expected[full], atol=1e-6) and (style[~full] == 0).all()


@pytest.mark.long
def test_the_multitask_policy_starts_as_the_base_for_any_target(smoke_cfg):
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from styleshot.algos.checkpoint import load_checkpoint
    from styleshot.algos.common import load_init_state
    from styleshot.algos.registry import load_actor
    from styleshot.algos.sac import make_sac
    from styleshot.envs import make_env
    from styleshot.stages import discriminator, pretrain

    tmp, cfg = smoke_cfg
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp)
        reward_disc, base = discriminator.ensure(cfg), pretrain.ensure(cfg, "checkpoint.pt")
    env = make_env(cfg.env, seed=0, num_envs=1, style_reward=ConditionedStyleReward(reward_disc.embed, FixedTarget([1, 0, 0, 0])))
    actor, loss, *_ = make_sac(cfg.algo, env, OBSERVATION_STYLE)
    load_init_state(loss, load_checkpoint(base, "sac"), env, OBSERVATION_STYLE)
    base_actor = load_actor(base, env.action_spec_unbatched, "sac")
    env.close()
    obs = torch.randn(64, 11)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        base_action = base_actor(TensorDict({"observation": obs}, [64]))["action"]
        for z in (torch.tensor([1.0, 0, 0, 0]), torch.tensor([0, 0, 0.6, 0.8]), torch.full((4,), 0.5)):
            conditioned = TensorDict({OBSERVATION_STYLE: torch.cat([obs, z.expand(64, -1)], -1)}, [64])
            assert torch.allclose(actor(conditioned)["action"], base_action, atol=1e-6)


@pytest.mark.long
def test_stage_baseline_multitask_builds_once_and_grades_zero_shot_toward_each_target(smoke_cfg):
    tmp, _ = smoke_cfg
    results = {}
    for style in ("mix_0011", "smooth"):
        with pytest.MonkeyPatch.context() as mp:
            mp.chdir(tmp)
            mp.setenv("STYLESHOT_LAUNCH_DIR", str(tmp))
            results[style] = dispatch(compose_cfg(["stage=baseline", "baseline=multitask", f"style={style}", *SMOKE,
                                                   *store_overrides(tmp)]))
    stages = runs_by_stage(client_for(tmp))
    assert len(stages["multitask"]) == 1  # one policy for every target
    assert results["mix_0011"]["policy"] == results["smooth"]["policy"]
    graded = [r for r in stages["baseline"] if r.data.params.get("baseline.name") == "multitask"]
    assert {r.data.params["style.name"] for r in graded} == {"mix_0011", "smooth"}
    for run in graded:
        m = run.data.metrics
        assert {"eval/style_cos", "eval/deterministic/style_cos", "eval/base/style_cos", "eval/reward_disc/style_cos"} <= set(m)
    assert "top2_accuracy" in " ".join(graded[0].data.metrics) or "top2_accuracy" in " ".join(graded[1].data.metrics)


@pytest.mark.long
def test_a_smoke_fig6_unseen_with_two_vectors_gives_a_report_row_per_vector(chain):
    """`experiment=fig6_unseen -m style.index=0,1` at smoke: two random vectors, each fine-tuned and graded on the
    multi-task policy zero-shot (built once); the report's Table 2 / Fig. 6 section has a row per vector, the
    share of wins over the two, and the scatter."""
    from conftest import run_recipe_and_report

    tmp = chain[0]
    section = run_recipe_and_report("fig6_unseen", ["style.index=0,1"], tmp, "fig6.md").split("### Table 2 / Fig. 6")[1]
    per_target, summary = section.split("Over the targets")
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in per_target.splitlines() if line.startswith("| random")]
    assert sorted(r[0] for r in rows) == ["random 0", "random 1"] and all(r[1] == "1" for r in rows)
    assert all(0 <= float(r[2]) <= 1 and 0 <= float(r[3]) <= 1 for r in rows)
    cos = next(line for line in summary.splitlines() if line.startswith("| cos "))
    assert cos.rstrip(" |").endswith(("0 of 2 (0 %)", "1 of 2 (50 %)", "2 of 2 (100 %)"))
    assert (tmp / "fig6_scatter.png").stat().st_size > 5_000
    assert len(runs_by_stage(client_for(tmp))["multitask"]) == 1  # built once for both vectors


@pytest.mark.long
def test_a_fine_tune_from_the_multitask_policy_starts_as_it_with_z_at_the_target(smoke_cfg):
    """`finetune.init=multitask`: with no update (one batch, inside learning_starts) the fine-tune's actor is the
    multi-task policy's, reading [observation, the target]; and the multi-task policy is not the base."""
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from styleshot.algos.registry import load_actor
    from styleshot.envs import make_env
    from styleshot.stages import multitask, pretrain

    tmp, _ = smoke_cfg
    overrides = ["stage=finetune", "finetune.init=multitask", "style=mix_0011", "finetune.total_frames=20",
                 "profile.video=false", "profile.eval_episodes=1", *SMOKE, *store_overrides(tmp)]
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp)
        mp.setenv("STYLESHOT_LAUNCH_DIR", str(tmp))
        cfg = compose_cfg(overrides)
        result = dispatch(cfg)
        policy, base = multitask.ensure(cfg), pretrain.ensure(cfg)
    env = make_env(cfg.env, seed=0, num_envs=1)
    spec = env.action_spec_unbatched
    env.close()
    multi_actor, base_actor = load_actor(policy, spec, "sac"), load_actor(base, spec, "sac")
    obs, z = torch.randn(64, 11), torch.tensor([0.0, 0.0, 1.0, 1.0]) / 2 ** 0.5
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        conditioned = TensorDict({OBSERVATION_STYLE: torch.cat([obs, z.expand(64, -1)], -1)}, [64])
        tuned, multi = result["actor"](conditioned.clone())["action"], multi_actor(conditioned.clone())["action"]
        based = base_actor(TensorDict({"observation": obs}, [64]))["action"]
    assert torch.allclose(tuned, multi, atol=1e-6)
    assert (multi - based).abs().mean() > 1e-3  # the multi-task policy has learned away from the base
    run = next(r for r in runs_by_stage(client_for(tmp))["finetune"] if r.data.params.get("finetune.init") == "multitask")
    assert "eval/style_cos" in run.data.metrics


def test_a_multitask_policy_of_another_width_is_one_sentence():
    from styleshot import StyleshotError
    from styleshot.stages.multitask import check_input_width

    state = lambda width: {"loss": {"actor_network_params.module.0.weight": torch.zeros(8, width)}}  # noqa: E731
    check_input_width(state(15), state(11), STYLES)
    with pytest.raises(StyleshotError, match=r"reads 13 inputs, but this fine-tune's observation and target give 15 "
                                             r"\(11 \+ 4 styles\)"):
        check_input_width(state(13), state(11), STYLES)
