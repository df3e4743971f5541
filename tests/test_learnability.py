"""The style reward's learnability test (the steering-reward issue, item 1): in the point env, where a
style is a known function of the policy, the same StyleReward, GB discriminator and SAC fine-tune
must move ẑ to the target at the paper's alpha, beyond what more training on the task alone does."""

from __future__ import annotations

import pytest
import torch

from conftest import SMOKE, all_runs, client_for, compose_cfg, store_overrides
from styleshot import StyleshotError
from styleshot.run import dispatch


@pytest.fixture(scope="module")
def jittery(tmp_path_factory):
    """`experiment=learnability` (target: jittery, alpha 0.4), its result and its MLflow run. The
    fine-tune and its control get 3,000 frames, half the experiment's: within a few thousand steps."""
    tmp = tmp_path_factory.mktemp("learnability")
    cfg = compose_cfg(["experiment=learnability", *SMOKE, *store_overrides(tmp), "profile.eval_episodes=5",
                       "profile.finetune.point_sac.total_frames=3000"])
    result = dispatch(cfg)
    (run,) = all_runs(client_for(tmp))
    return cfg, result, run


def test_the_scripted_styles_are_told_apart_by_both_families(jittery):
    _, result, _ = jittery
    assert result["reward_report"]["macro avg"]["f1-score"] > 0.9  # GB, on the half it was not fitted on
    assert result["grader_report"]["macro avg"]["f1-score"] > 0.9  # random forest, likewise


def test_sac_climbs_the_style_reward_at_the_papers_alpha_and_keeps_the_task(jittery):
    cfg, result, run = jittery
    assert cfg.reward.alpha == 0.4
    final = result["final"]
    # The grader (another family than the reward's) reads the fine-tune as jittery, the control not.
    assert final["eval/style_vector_jittery"] > 0.8
    assert final["eval/control/style_vector_jittery"] < 0.5
    assert final["eval/style_cos_gain"] > 0.3
    assert final["train/style_reward_last_fifth"] > 1.2 * final["train/style_reward_first_fifth"]
    assert final["eval/return"] >= 0.95 * final["eval/control/return"]  # the task is kept
    for key in ("eval/style_cos", "eval/control/style_cos", "eval/base/style_cos", "eval/deterministic/style_cos",
                "eval/reward_disc/style_cos", "base/eval/return", "control/train/env_reward", "train/style_reward"):
        assert key in run.data.metrics, key


def test_the_point_env_holds_the_position_and_the_previous_action():
    from omegaconf import OmegaConf

    from styleshot.envs.point import STEP_SIZE, make_point_env, point_features

    env = make_point_env(OmegaConf.create({"episode_steps": 7}), seed=3)
    td = env.rollout(10, break_when_any_done=True)
    assert td.shape == (7,) and bool(td["next", "truncated"][-1])
    x, a = td["observation"][:, 0], td["action"][:, 0]
    assert torch.allclose(td["next", "observation"][:, 0], (x + STEP_SIZE * a).clamp(-2, 2))
    assert torch.equal(td["next", "observation"][:, 1], a)
    assert torch.allclose(td["next", "reward"][:, 0], 1 - td["next", "observation"][:, 0].abs())
    with pytest.raises(ValueError, match=r"point_features needs observations \[N, L, 2\]"):
        point_features(td["observation"][None], td["observation"][None])


@pytest.mark.parametrize("overrides,message", [
    (["env=point"], "env=point runs stage=learnability only"),
    (["stage=learnability"], "env=point runs stage=learnability only"),
    (["experiment=learnability", "algo=ppo"], "stage=learnability fine-tunes with algo=sac, not algo=ppo."),
    (["experiment=learnability", "style.vector=[1,0]"], "style.vector has 2 entries but this env has 3 styles"),
])
def test_bad_learnability_settings_get_one_sentence(overrides, message):
    from styleshot.validation import validate

    with pytest.raises(StyleshotError, match=message):
        validate(compose_cfg([*SMOKE, *overrides]))
