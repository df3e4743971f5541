"""StyleReward on hand-built batches, the schedules, the buffer-side mix, and specs on a real env."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Unbounded

from conftest import compose_cfg
from styleshot import StyleshotError
from styleshot.envs import make_env
from styleshot.reward.schedules import ConstantSchedule, LinearSchedule, make_schedule
from styleshot.reward.training import StyleTraining, mix_rewards
from styleshot.reward.transform import StyleReward, style_reward

L = 4


def make_spec():
    from torchrl.data import Composite

    return Composite(observation=Unbounded(shape=(2, 2)), shape=(2,))


def embed_by_last_obs(obs, act):
    """ẑ = one-hot of the window's last observation's first entry (a known, checkable embedding)."""
    return torch.nn.functional.one_hot(obs[:, -1, 0].long(), 2).float()


def step(t, obs0, reward=1.0):
    """One transform step on a batch of 2 sub-envs whose observation's first entry is `obs0`."""
    td = TensorDict({"observation": torch.tensor([[obs0[0], 0.0], [obs0[1], 0.0]]),
                     "action": torch.zeros(2, 1)}, batch_size=[2])
    nxt = TensorDict({"reward": torch.full((2, 1), reward)}, batch_size=[2])
    return t._step(td, nxt)


def test_nothing_is_added_until_the_window_fills_then_alpha_cos2():
    t = StyleReward(embed_by_last_obs, target=[1.0, 1.0], window=L, alpha=0.4)
    for _ in range(L - 1):
        out = step(t, (0, 1))
        assert torch.equal(out["style_reward"], torch.zeros(2, 1))
        assert torch.equal(out["style_vector"], torch.zeros(2, 2))
        assert torch.equal(out["reward"], out["env_reward"])  # no weight: reward untouched
    out = step(t, (0, 1))
    # one-hot ẑ against (1, 1)/√2: cos = 1/√2, so α·cos² = 0.2 for both sub-envs.
    assert torch.allclose(out["style_reward"], torch.full((2, 1), 0.4 * 0.5))
    assert torch.equal(out["style_vector"], torch.tensor([[1.0, 0.0], [0.0, 1.0]]))


def test_distance_kind_and_known_vectors():
    z, target = torch.tensor([[1.0, 0.0], [0.6, 0.8]]), torch.tensor([0.6, 0.8])
    assert torch.allclose(style_reward(z, target, "cos2", 0.4), torch.tensor([0.4 * 0.36, 0.4]))
    on_simplex = target / target.sum()  # (3/7, 4/7)
    expected = 1 - (z - on_simplex).norm(dim=-1) / math.sqrt(2)
    assert torch.allclose(style_reward(z, target, "distance"), expected)


@pytest.mark.parametrize("target", [[0.0, 0.0, 1.0, 1.0], [0.05, 0.95, 0.05, 0.05], [0.2, 0.3, 0.8, 0.3]])
def test_the_distance_reward_peaks_where_z_hat_is_the_requested_mix(target):
    """Over the whole simplex (a dense grid and random draws), the maximum is at ẑ = z / Σz, where it is 1."""
    unit = torch.tensor(target) / torch.tensor(target).norm()  # as StyleReward holds it
    mix = unit / unit.sum()
    torch.manual_seed(0)
    draws = torch.distributions.Dirichlet(torch.ones(4)).sample((20_000,))
    candidates = torch.cat([draws, mix[None], torch.eye(4), unit[None] / unit.sum()])
    reward = style_reward(candidates, unit, "distance")
    best = candidates[reward.argmax()]
    assert torch.allclose(best, mix, atol=1e-6) and reward.max() == pytest.approx(1.0)
    assert (reward[:-6] < 1.0).all()


def test_a_reset_clears_only_the_reset_sub_env():
    t = StyleReward(embed_by_last_obs, target=[0.0, 1.0], window=L, alpha=1.0)
    for _ in range(L):
        step(t, (1, 1))
    t._reset(TensorDict({"_reset": torch.tensor([[True], [False]])}, batch_size=[2]), TensorDict({}, batch_size=[2]))
    out = step(t, (1, 1))
    assert out["style_reward"].flatten().tolist() == [0.0, 1.0]  # sub-env 0 starts a new window
    for _ in range(L - 2):
        out = step(t, (1, 1))
    assert out["style_reward"].flatten().tolist() == [0.0, 1.0]
    out = step(t, (1, 1))
    assert out["style_reward"].flatten().tolist() == [1.0, 1.0]


def test_the_transform_leaves_the_env_reward_and_eq3_mixes_the_two():
    t = StyleReward(embed_by_last_obs, target=[0.0, 1.0], window=2, alpha=1.0)
    step(t, (1, 1), reward=2.0)
    out = step(t, (1, 1), reward=2.0)
    assert torch.equal(out["reward"], torch.full((2, 1), 2.0)) and torch.equal(out["env_reward"], out["reward"])
    assert torch.equal(out["style_reward"], torch.ones(2, 1))  # scored, not mixed: the loops mix (Eq. 3)
    mixed = mix_rewards(torch.tensor([1.0, 2.0]), torch.tensor([2.0, 0.0]), 0.75)
    assert mixed.tolist() == [2.5, 2.0]
    # reward.env_weight scales the env term; 0 leaves the style reward alone (the diagnostic's form).
    assert mix_rewards(torch.tensor([1.0, 2.0]), torch.tensor([2.0, 0.0]), 0.75, env_weight=0.0).tolist() == [1.5, 0.0]
    training = StyleTraining(StyleReward(lambda o, a: o[:, 0, :2], [1.0, 0.0], window=2), lambda c: 0.5, env_weight=2.0)
    assert training.mix(torch.tensor([1.0]), torch.tensor([4.0]), 0.5).tolist() == [4.0]


def test_schedules_follow_eq2_and_reject_bad_bounds():
    s = LinearSchedule(0.1, 1.0, 40, 400)
    assert (s(0), s(40), s(220), s(400), s(1000)) == pytest.approx((0.1, 0.1, 0.55, 1.0, 1.0))
    assert ConstantSchedule(0.6)(7) == 0.6
    with pytest.raises(StyleshotError, match=r"schedule.c_max \(40\) must be greater than schedule.c_min \(40\)"):
        LinearSchedule(0.1, 1.0, 40, 40)
    smoke = make_schedule(compose_cfg(["profile=smoke"]).schedule, 0.04)
    assert (smoke.c_min, smoke.c_max) == (2, 16)


def test_style_training_weights_each_batch_by_the_schedule():
    t = StyleReward(embed_by_last_obs, target=[0.0, 1.0], window=2)
    training = StyleTraining(t, LinearSchedule(0.0, 1.0, 0, 10))
    batch = TensorDict({"next": {"env_reward": torch.ones(4, 1), "style_reward": torch.full((4, 1), 0.4),
                                 "style_vector": torch.tensor([[0.0, 1.0]] * 4)}}, batch_size=[4])
    weight, logged = training.start_iteration(3, batch)
    assert weight == pytest.approx(0.3) and logged["train/style_weight"] == weight
    assert logged["train/total_reward"] == pytest.approx(1 + 0.3 * 0.4) and logged["train/style_cos"] == pytest.approx(1.0)


def test_normalize_puts_the_style_term_at_the_env_rewards_running_scale():
    t = StyleReward(embed_by_last_obs, target=[0.0, 1.0], window=2)
    training = StyleTraining(t, ConstantSchedule(0.5), normalize=True)
    assert training.style_scale == 1.0  # nothing collected yet
    batch = lambda env_r: TensorDict({"next": {"env_reward": torch.tensor(env_r).unsqueeze(-1),  # noqa: E731
                                               "style_reward": torch.full((2, 1), 0.4),
                                               "style_vector": torch.tensor([[0.0, 1.0]] * 2)}}, batch_size=[2])
    _, logged = training.start_iteration(1, batch([3.0, -1.0]))
    assert training.style_scale == pytest.approx(2.0) and logged["train/style_scale"] == pytest.approx(2.0)
    assert logged["train/total_reward"] == pytest.approx(1.0 + 0.5 * 2.0 * 0.4)
    training.start_iteration(2, batch([6.0, 6.0]))  # the mean |r| over all 4 frames so far
    assert training.style_scale == pytest.approx(4.0)
    assert training.mix(torch.tensor([1.0]), torch.tensor([0.25]), 0.5).tolist() == [1.5]
    plain = StyleTraining(t, ConstantSchedule(0.5))
    plain.start_iteration(1, batch([3.0, -1.0]))
    assert plain.style_scale == 1.0 and plain.mix(torch.tensor([1.0]), torch.tensor([0.25]), 0.5).tolist() == [1.125]


def test_bad_reward_settings_get_one_sentence():
    with pytest.raises(ValueError, match="window must be at least 2 steps, got 1"):
        StyleReward(embed_by_last_obs, [1.0, 0.0], window=1)
    with pytest.raises(ValueError, match="'cos' is not a valid RewardKind"):
        StyleReward(embed_by_last_obs, [1.0, 0.0], kind="cos")


def test_the_transformed_hopper_env_passes_check_env_specs():
    from torchrl.envs.utils import check_env_specs

    cfg = compose_cfg(["profile=smoke"])

    def embed(obs, act):  # any ẑ on the simplex; the real discriminator is exercised in test_finetune
        return torch.softmax(obs[:, :, :4].mean(1), dim=-1)

    for n in (1, 2):
        env = make_env(cfg.env, seed=0, num_envs=n, style_reward=StyleReward(embed, [0, 0, 1, 1], window=3))
        check_env_specs(env)
        td = env.rollout(5)
        assert td["next", "style_vector"].shape[-1] == 4 and (td["next", "style_reward"][..., 2:, :] > 0).all()
        env.close()


@pytest.mark.parametrize("num_envs", [1, 2])
def test_batch_scoring_gives_the_step_scoring_rewards(num_envs):
    """Same env seed, same deterministic policy: scoring per batch reproduces scoring per step,
    across batch boundaries (25-frame batches < the 40-step window) and episode resets."""
    from hydra.utils import instantiate
    from tensordict.nn import TensorDictModule

    cfg = compose_cfg(["profile=smoke"])  # 60-step episodes: they end inside batches, windows fill at 40

    def embed(obs, act):
        return torch.softmax(torch.cat([obs[:, :, :2].mean(1), act[:, :, :2].std(1)], -1), dim=-1)

    torch.manual_seed(0)
    net = torch.nn.Linear(11, 3)
    batches = {}
    for scoring in ("step", "batch"):
        t = StyleReward(embed, [0, 0, 1, 1], window=40, scoring=scoring)
        env = make_env(cfg.env, seed=0, num_envs=num_envs, style_reward=t)
        policy = TensorDictModule(lambda o: torch.tanh(net(o)).detach(), in_keys=["observation"], out_keys=["action"])
        collector = instantiate(cfg.algo.collector, total_frames=-1, init_random_frames=0,
                                frames_per_batch=25 * num_envs)(create_env_fn=env, policy=policy)
        batches[scoring] = [t.score_batch(b) if scoring == "batch" else b for b, _ in zip(collector, range(8))]
        collector.shutdown()
    done = torch.stack([b["next", "done"] for b in batches["step"]])
    assert done.any(), "no episode ended: the reset path was not exercised"
    for s, b in zip(batches["step"], batches["batch"]):
        assert torch.equal(s["next", "step_count"], b["next", "step_count"])
        assert torch.allclose(s["next", "style_reward"], b["next", "style_reward"], atol=1e-6)
        assert torch.allclose(s["next", "style_vector"], b["next", "style_vector"], atol=1e-6)
    assert sum((b["next", "style_reward"] > 0).sum().item() for b in batches["batch"]) > 0


def window_embed(obs, act):
    """A known ẑ of Hopper windows [N, L, 11], [N, L, 3]: a softmax of two observation means and two action stds."""
    return torch.softmax(torch.cat([obs[:, :, :2].mean(1), act[:, :, :2].std(1)], -1), dim=-1)


def collected_sequence(transform, torch_seed: int, env_seed: int, batches: int):
    """`batches` 50-frame batches of one smoke Hopper env (60-step episodes) through `transform`, acted by a
    fixed random linear policy: a replay buffer's transitions in collection order."""
    from hydra.utils import instantiate
    from tensordict.nn import TensorDictModule

    cfg = compose_cfg(["profile=smoke"])
    torch.manual_seed(torch_seed)
    net = torch.nn.Linear(11, 3)
    env = make_env(cfg.env, seed=env_seed, num_envs=1, style_reward=transform)
    policy = TensorDictModule(lambda o: torch.tanh(net(o)).detach(), in_keys=["observation"], out_keys=["action"])
    collector = instantiate(cfg.algo.collector, total_frames=-1, init_random_frames=0, frames_per_batch=50)(
        create_env_fn=env, policy=policy)
    seq = torch.cat([b.reshape(-1) for b, _ in zip(collector, range(batches))])
    collector.shutdown()
    return seq


def test_score_sequence_relabels_a_stored_sequence_as_collection_scored_it():
    """A replay buffer's single-env transitions in collection order (episodes ending inside them):
    `score_sequence` gives each step the style reward the transform wrote while collecting."""
    embed = window_embed
    seq = collected_sequence(StyleReward(embed, [0, 1, 1, 0], window=40, scoring="step"), torch_seed=1, env_seed=3, batches=5)
    assert seq["next", "done"].sum() >= 3
    relabel = StyleReward(embed, [0, 1, 1, 0], window=40)
    rewards = relabel.score_sequence(seq["observation"], seq["action"], seq["next", "done"])
    assert torch.allclose(rewards, seq["next", "style_reward"], atol=1e-6)
    assert ((rewards > 0).reshape(-1) == (seq["next", "step_count"] >= 40).reshape(-1)).all()


def test_a_replayed_base_buffer_observes_what_collection_would_have_written():
    """finetune.base_buffer_frames with observe_features: `base_replay` gives each replayed transition the
    `observation_style` (observation, running ẑ, the window's features) before and after its step that
    the observing transform wrote while collecting, across episode resets; the base's buffer holds none."""
    from styleshot.stages.finetune import base_replay

    def features(obs, act):
        return torch.cat([obs[:, :, 3:5].std(1), act.diff(dim=1).norm(dim=-1).mean(1, keepdim=True)], -1)

    def observing():
        return StyleReward(window_embed, [0, 1, 1, 0], window=40, scoring="step", observe=True, features=features,
                           feature_dim=3, action_dim=3)

    seq = collected_sequence(observing(), torch_seed=2, env_seed=5, batches=4)
    assert seq["next", "done"].sum() >= 2
    stored = seq.select("observation", "action", ("next", "observation"), ("next", "reward"), ("next", "done"))
    replayed = base_replay({"buffer": stored.to_dict(), "buffer_len": len(seq)}, len(seq), observing(), n_steps=1, gamma=0.99)
    for key in ("observation_style", ("next", "observation_style")):
        assert torch.allclose(replayed[key], seq[key], atol=1e-6), key
    assert replayed["next", "observation_style"][:, 11 + 4:].abs().sum() > 0  # the features were observed
    assert torch.equal(replayed["next", "observation_style"][:, -3:], seq["action"])  # and the action just taken


def test_observe_style_appends_the_running_z_hat_to_the_next_observation():
    t = StyleReward(embed_by_last_obs, target=[1.0, 1.0], window=L, observe=True)
    reset = t._reset(None, TensorDict({"observation": torch.ones(2, 2)}, batch_size=[2]))
    assert torch.equal(reset["observation_style"], torch.tensor([[1.0, 1, 0, 0], [1, 1, 0, 0]]))
    for k in range(L):
        td = TensorDict({"observation": torch.tensor([[0.0, 5.0], [1.0, 5.0]]), "action": torch.zeros(2, 1)}, batch_size=[2])
        nxt = t._step(td, TensorDict({"reward": torch.ones(2, 1), "observation": torch.full((2, 2), float(k))}, batch_size=[2]))
        z = torch.zeros(2, 2) if k < L - 1 else torch.eye(2)  # ẑ of the window that ends at this action
        assert torch.equal(nxt["observation_style"], torch.cat([torch.full((2, 2), float(k)), z], -1)), k
    with pytest.raises(ValueError, match="observe=True needs step scoring"):
        StyleReward(embed_by_last_obs, [1.0, 0.0], observe=True, scoring="batch")


def test_observe_features_appends_the_windows_features_after_z_hat():
    window_mean = lambda obs, act: obs.mean(dim=1)  # noqa: E731 a known "feature": the window's mean observation
    t = StyleReward(embed_by_last_obs, target=[1.0, 1.0], window=L, observe=True, features=window_mean, feature_dim=2)
    assert t.transform_observation_spec(make_spec())["observation_style"].shape[-1] == 2 + 2 + 2
    reset = t._reset(None, TensorDict({"observation": torch.ones(2, 2)}, batch_size=[2]))
    assert torch.equal(reset["observation_style"], torch.tensor([[1.0, 1, 0, 0, 0, 0]] * 2))
    for k in range(L):
        td = TensorDict({"observation": torch.tensor([[0.0, float(k)], [1.0, float(k)]]), "action": torch.zeros(2, 1)}, batch_size=[2])
        nxt = t._step(td, TensorDict({"reward": torch.ones(2, 1), "observation": torch.zeros(2, 2)}, batch_size=[2]))
        observed = nxt["observation_style"][:, 2:]
        if k < L - 1:
            assert torch.equal(observed, torch.zeros(2, 4)), k  # nothing until the window fills
    mean_k = (L - 1) / 2
    assert torch.equal(observed, torch.tensor([[1.0, 0, 0.0, mean_k], [0, 1, 1.0, mean_k]]))
    with pytest.raises(ValueError, match="features and actions are observed only with observe=True"):
        StyleReward(embed_by_last_obs, [1.0, 0.0], features=window_mean, feature_dim=2)


def test_observe_action_appends_the_last_action_from_the_first_step():
    """finetune.probe.observe_action: after ẑ (zeros until the window fills), the action just taken; zeros at a reset."""
    t = StyleReward(embed_by_last_obs, target=[1.0, 1.0], window=L, observe=True, action_dim=1)
    assert t.transform_observation_spec(make_spec())["observation_style"].shape[-1] == 2 + 2 + 1
    reset = t._reset(None, TensorDict({"observation": torch.ones(2, 2)}, batch_size=[2]))
    assert torch.equal(reset["observation_style"], torch.tensor([[1.0, 1, 0, 0, 0]] * 2))
    for k in range(L):
        act = torch.tensor([[0.1 * k], [-0.2 * k]])
        td = TensorDict({"observation": torch.tensor([[0.0, 5.0], [1.0, 5.0]]), "action": act}, batch_size=[2])
        nxt = t._step(td, TensorDict({"reward": torch.ones(2, 1), "observation": torch.zeros(2, 2)}, batch_size=[2]))
        z = torch.zeros(2, 2) if k < L - 1 else torch.eye(2)
        assert torch.equal(nxt["observation_style"], torch.cat([torch.zeros(2, 2), z, act], -1)), k
    with pytest.raises(ValueError, match="features and actions are observed only with observe=True"):
        StyleReward(embed_by_last_obs, [1.0, 0.0], action_dim=1)


def test_widened_networks_act_as_the_base_did_until_they_learn_the_z_hat_inputs():
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from styleshot.algos.common import load_init_state
    from styleshot.algos.sac import make_sac

    cfg = compose_cfg(["profile=smoke"])
    embed = lambda obs, act: torch.softmax(obs[:, :, :4].mean(1), dim=-1)  # noqa: E731
    plain = make_env(cfg.env, seed=0, num_envs=1)
    observing = make_env(cfg.env, seed=0, num_envs=1, style_reward=StyleReward(embed, [0, 0, 1, 1], window=3, observe=True))
    torch.manual_seed(0)
    _, base_loss, *_ = make_sac(cfg.algo, plain)
    actor, loss, *_ = make_sac(cfg.algo, observing, "observation_style")
    load_init_state(loss, {"loss": base_loss.state_dict()}, observing, "observation_style")
    td = observing.rollout(6)  # ẑ is non-zero from step 3 on
    assert (td["observation_style"][3:, 11:].sum(-1) > 0).all()
    base_q = base_loss.qvalue_network
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        wide = actor(td.clone())["action"]
        narrow = base_loss.actor_network(td.clone().exclude("observation_style"))["action"]
    assert torch.allclose(wide, narrow, atol=1e-6)
    with loss.qvalue_network_params[0].to_module(loss.qvalue_network):
        wide_q = loss.qvalue_network(td.clone())["state_action_value"]
    with base_loss.qvalue_network_params[0].to_module(base_q):
        narrow_q = base_q(td.clone())["state_action_value"]
    assert torch.allclose(wide_q, narrow_q, atol=1e-5)
    plain.close()
    observing.close()
