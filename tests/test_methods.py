"""The fine-tune methods' own parts (finetune/method=anchored, adversarial), on small tensors."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType, set_exploration_type

from styleshot.algos.anchor import TargetAnchor
from styleshot.algos.sac import make_qvalue, make_sac_actor, make_sac_loss
from styleshot.config import compose
from styleshot.reward.amp import FEATURES_KEY, FULL_KEY, AdversarialStyleReward
from styleshot.reward.constraint import ReturnFloorMultiplier

SPEC = Bounded(-1.0, 1.0, shape=(2,))


def sac_loss():
    algo = compose(["algo=sac"]).algo
    actor = make_sac_actor(3, SPEC, [32, 32])
    return make_sac_loss(algo, actor, make_qvalue(3, 2, [32, 32]), SPEC)[0]


def test_the_anchor_draws_each_source_at_its_share_and_its_floor_lowers_the_bc_weight():
    """Two sources of 10 and 1,000 pairs at shares 0.75 / 0.25 are drawn 3 : 1 whatever their sizes; a finished
    episode below the floor raises the multiplier and lowers the weight, one above it lowers the multiplier back."""
    small = (torch.zeros(10, 3), torch.zeros(10, 2), 0.75)
    large = (torch.ones(1000, 3), torch.zeros(1000, 2), 0.25)
    multiplier = ReturnFloorMultiplier(reference=100.0, floor=0.9, lr=1.0, max_multiplier=10.0)
    anchor = TargetAnchor([small, large], SPEC, bc_weight=2.0, q_scale=2.5, q_filter=True, batch_size=4000, seed=0,
                          multiplier=multiplier)
    obs, _ = anchor.sample()
    assert (obs[:, 0] == 0).float().mean().item() == pytest.approx(0.75, abs=0.03)
    batch = TensorDict({"next": {"done": torch.tensor([[True], [False]]), "episode_reward": torch.tensor([[40.0], [0.0]])}},
                       batch_size=[2])
    anchor.observe(batch)  # 40 against a floor of 90: the shortfall is half the base's return
    assert multiplier.value == pytest.approx(0.5) and anchor.weight == pytest.approx(2.0 / 1.5)
    batch["next", "episode_reward"] = torch.tensor([[140.0], [0.0]])
    anchor.observe(batch)
    assert multiplier.value == 0.0 and anchor.weight == 2.0


def test_the_anchor_term_pulls_the_actor_to_the_target_actions_and_the_q_filter_drops_the_worse_ones():
    """Steps on the anchor's term alone move the actor's mode to the target's actions; with the critic rating every
    target action below the policy's, the Q filter keeps none, and the term carries no gradient."""
    torch.manual_seed(0)
    loss = sac_loss()
    obs, act = torch.randn(64, 3), torch.full((64, 2), 0.5)
    anchor = TargetAnchor([(obs, act, 1.0)], SPEC, bc_weight=1.0, q_scale=2.5, q_filter=False, batch_size=64, seed=0)
    optim = torch.optim.Adam(loss.actor_network_params.values(True, True), lr=3e-3)
    for _ in range(300):
        _, bc = anchor.actor_terms(loss)
        optim.zero_grad()
        bc.backward()
        optim.step()
    with loss.actor_network_params.to_module(loss.actor_network), set_exploration_type(ExplorationType.DETERMINISTIC):
        mode = loss.actor_network(TensorDict({"observation": obs}, batch_size=[64]))["action"]
    assert (mode - 0.5).abs().max().item() < 0.1 and anchor.metrics()["train/anchor_q_filter_share"] == 1.0
    anchor.q_filter = True  # a critic that rates the target's action (0.5, 0.5) below any other
    anchor._q = lambda loss_, o, a: -(a == 0.5).all(-1).float()  # noqa: E731
    _, bc = anchor.actor_terms(loss)
    assert anchor.metrics()["train/anchor_q_filter_share"] == 0.0 and bc.item() == 0.0


def adversarial(target_features, **kwargs):
    settings = dict(alpha=1.0, hidden_sizes=[32], lr=3e-3, updates_per_batch=1, batch_size=64, grad_penalty=1.0,
                    replay_windows=100, warmup_updates=0, seed=0) | kwargs
    embed = lambda obs, act: torch.full((len(obs), 2), 0.5)  # noqa: E731
    features = lambda obs, act: obs[:, :, 0].mean(1, keepdim=True)  # noqa: E731  the window's mean of its first column
    return AdversarialStyleReward(embed, [1.0, 0.0], 4, features, target_features,
                                  torch.full((len(target_features),), 1 / len(target_features)), **settings)


def test_the_online_discriminator_learns_the_target_apart_and_pays_it_more():
    """LSGAN steps on target windows at +1 against policy windows at −1: the target's reward ends above the policy's
    by a wide margin, in [0, α]."""
    reward = adversarial(torch.full((200, 1), 1.0))
    policy = torch.full((50, 1), -1.0)
    for _ in range(300):
        reward.update(policy)
    paid_target, paid_policy = reward.reward_of(torch.ones(1, 1)).item(), reward.reward_of(-torch.ones(1, 1)).item()
    assert 0.8 < paid_target <= 1.0 and 0 <= paid_policy < 0.2
    assert reward.last["train/adversarial_d_target"] > reward.last["train/adversarial_d_policy"] + 1


def test_the_replay_keeps_the_last_windows_and_a_minibatch_is_paid_by_the_current_discriminator():
    """The replay is a ring of `replay_windows`; `relabel` overwrites a sampled minibatch's stored style reward with the
    current D's, 0 where the window was not full."""
    reward = adversarial(torch.ones(10, 1), replay_windows=5)
    reward.remember(torch.arange(7.0).unsqueeze(-1))
    assert reward.replay_len == 5 and sorted(reward.replay.squeeze(-1).tolist()) == [2.0, 3.0, 4.0, 5.0, 6.0]
    sample = TensorDict({"next": {"style_reward": torch.full((3, 1), 9.0), FEATURES_KEY: torch.ones(3, 1),
                                  FULL_KEY: torch.tensor([[True], [True], [False]])}}, batch_size=[3])
    reward.relabel(sample)
    paid = sample["next", "style_reward"].squeeze(-1)
    assert paid[0].item() == pytest.approx(reward.reward_of(torch.ones(1, 1)).item()) and paid[2].item() == 0.0


def test_a_batch_is_scored_after_its_windows_train_the_discriminator_and_its_features_are_stored():
    """`score_batch`: one env's 10 steps with a 4-step window; steps 4.. are full, their features (the window's mean of
    the first observation column) are written beside a full flag, and D trains on them first."""
    reward = adversarial(torch.ones(10, 1))
    obs = torch.arange(10.0).unsqueeze(-1).expand(10, 3).clone()
    batch = TensorDict({"observation": obs, "action": torch.zeros(10, 2),
                        "next": {"step_count": torch.arange(1, 11).unsqueeze(-1), "reward": torch.zeros(10, 1),
                                 "style_reward": torch.zeros(10, 1), "style_vector": torch.zeros(10, 2)}}, batch_size=[10])
    before = [p.clone() for p in reward.discriminator.parameters()]
    reward.score_batch(batch)
    full = batch["next", FULL_KEY].squeeze(-1)
    assert full.tolist() == [False] * 3 + [True] * 7
    assert batch["next", FEATURES_KEY][full].squeeze(-1).tolist() == [1.5, 2.5, 3.5, 4.5, 5.5, 6.5, 7.5]
    assert any(not torch.equal(a, b) for a, b in zip(before, reward.discriminator.parameters()))
    assert (batch["next", "style_reward"][~full] == 0).all() and reward.replay_len == 7


def test_hoppers_default_method_is_anchored_and_the_papers_recipes_and_other_envs_keep_the_paper():
    assert compose([]).finetune.method.name == "anchored"
    assert compose(["style=demo"]).finetune.method.name == "anchored"
    for overrides in (["finetune/method=paper"], ["+lever=paper"], ["experiment=table2_mixes"], ["env=overcooked", "algo=ppo"],
                      ["env=point"]):
        assert compose(overrides).finetune.method.name == "paper", overrides
    assert compose(["experiment=table5_single_styles", "finetune/method=anchored"]).finetune.method.name == "anchored"


def test_the_control_of_a_fine_tune_is_the_job_that_finetune_method_paper_reward_alpha_0_composes():
    from styleshot.stages.finetune import control_cfg, job_key

    for overrides in ([], ["style=smooth", "seed=56", "finetune/method=adversarial"]):
        mine = compose(overrides)
        assert job_key(control_cfg(mine)) == job_key(compose([*overrides, "finetune/method=paper", "reward.alpha=0"]))
        assert job_key(control_cfg(mine)) != job_key(mine)


def test_the_verdict_reads_both_views_the_kept_return_and_the_target_statistics_way():
    """posture + speed on top in the sampled view only; 0.95 / 0.80 of the base's return; abs_angle down (posture's
    way) in both views, x_vel up in the sampled view only; the control's numbers after it."""
    from styleshot.stages.finetune import verdict

    styles = ["smooth", "energy", "posture", "speed"]
    statistics = {"smooth": "action_change", "energy": "energy", "posture": "abs_angle", "speed": "x_vel"}
    final = {"eval/return": 950.0, "eval/base/return": 1000.0, "eval/deterministic/return": 800.0,
             "eval/base/deterministic/return": 1000.0, "eval/stats/abs_angle_ratio": 0.6, "eval/deterministic/stats/abs_angle_ratio": 0.7,
             "eval/stats/x_vel_ratio": 1.2, "eval/deterministic/stats/x_vel_ratio": 0.9}
    final |= {f"eval/style_vector_{s}": v for s, v in zip(styles, (0.1, 0.1, 0.4, 0.4))}
    final |= {f"eval/deterministic/style_vector_{s}": v for s, v in zip(styles, (0.5, 0.1, 0.3, 0.1))}
    control = {k: v for k, v in final.items() if "style_vector" not in k} | {f"{view}/style_vector_{s}": 0.25
                                                                              for view in ("eval", "eval/deterministic") for s in styles}
    control["eval/style_vector_smooth"] = control["eval/deterministic/style_vector_energy"] = 0.4
    line = verdict(final, ["posture", "speed"], styles, statistics, control)
    assert line == ("Target posture + speed (sampled / mode): the top 2 yes / no; return 0.95 / 0.80 × the base's; "
                    "abs_angle 0.60 / 0.70 ×, x_vel 1.20 / 0.90 × (its way: yes / no); α = 0 control: the top 2 no / no; "
                    "return 0.95 / 0.80 × the base's; abs_angle 0.60 / 0.70 ×, x_vel 1.20 / 0.90 × (its way: yes / no).")
    assert verdict({"eval/return": 5.0, "eval/base/return": 0.0}, ["selfish"], ["selfish", "other"], {}) == \
        "Target selfish (sampled / mode): the top style no / no; return nan / nan × the base's."
    kept_base = verdict(final | {"select/kept_frames": 0.0}, ["posture", "speed"], styles, statistics)
    assert "(the base's own weights, kept: no fine-tuned weights kept the floor" in kept_base
    assert "base's own weights" not in verdict(final | {"select/kept_frames": 5000.0}, ["posture", "speed"], styles, statistics)


def test_only_stage_finetune_runs_a_method_so_hoppers_default_never_refuses_another_stage():
    """At Hopper's default (anchored) a baseline, a PPO base and GAIL's own fine-tune (the paper's form) pass; a
    Hopper PPO fine-tune is refused with the sentence naming finetune/method=paper; bad settings fail at any stage."""
    from styleshot import StyleshotError
    from styleshot.stages.finetune import paper_form
    from styleshot.validation import validate

    for overrides in (["stage=baseline", "baseline=gail", "style=smooth"], ["stage=baseline", "baseline=bc", "style=smooth"],
                      ["stage=pretrain", "algo=ppo"], ["stage=experts"]):
        cfg = compose(overrides)
        assert cfg.finetune.method.name == "anchored"
        validate(cfg)
    assert paper_form(compose(["stage=baseline", "baseline=gail", "style=smooth"])).finetune.method.name == "paper"
    with pytest.raises(StyleshotError, match=r"^finetune/method=anchored \(env=hopper's default\) puts .* use finetune/method=paper\.$"):
        validate(compose(["finetune.algo=ppo", "finetune.base_buffer_frames=0"]))
    with pytest.raises(StyleshotError, match="finetune.method.task_floor is a share of the base's return"):
        validate(compose(["stage=pretrain", "finetune.method.task_floor=2"]))
