"""finetune.probe.credit (styleshot.reward.credit): the difference reward, on collected Hopper batches and replayed sequences."""

from __future__ import annotations

import pytest
import torch

from conftest import compose_cfg
from styleshot.envs import make_env
from styleshot.reward.credit import CreditedStyleReward
from styleshot.reward.transform import StyleReward, style_reward
from test_reward import window_embed

TARGET, WINDOW = [0, 1, 1, 0], 40


def collect_scored(transform, batches: int = 5):
    """`batches` 50-frame batches of one smoke Hopper env (60-step episodes, so windows span batches and resets),
    acted by a fixed random linear policy, each scored by `transform.score_batch`: transitions in collection order."""
    from hydra.utils import instantiate
    from tensordict.nn import TensorDictModule

    cfg = compose_cfg(["profile=smoke"])
    torch.manual_seed(4)
    net = torch.nn.Linear(11, 3)
    env = make_env(cfg.env, seed=7, num_envs=1, style_reward=transform)
    policy = TensorDictModule(lambda o: torch.tanh(net(o)).detach(), in_keys=["observation"], out_keys=["action"])
    collector = instantiate(cfg.algo.collector, total_frames=-1, init_random_frames=0, frames_per_batch=50)(
        create_env_fn=env, policy=policy)
    seq = torch.cat([transform.score_batch(b).reshape(-1) for b, _ in zip(collector, range(batches))])
    collector.shutdown()
    return seq


def by_hand(seq, credit: float):
    """Each step's credited reward computed from its definition, window by window."""
    obs, act = seq["observation"], seq["action"]
    steps = seq["next", "step_count"].reshape(-1)
    out = torch.zeros(len(seq))
    target = torch.tensor(TARGET, dtype=torch.float32)
    target = target / target.norm()
    for t in torch.nonzero(steps >= WINDOW).flatten().tolist():
        o, a = obs[t - WINDOW + 1:t + 1][None], act[t - WINDOW + 1:t + 1][None]
        score = style_reward(window_embed(o, a), target)
        default = a.clone()
        default[0, -1] = a[0, :-1].mean(0)
        out[t] = score + credit * WINDOW * (score - style_reward(window_embed(o, default), target))
    return out


def test_the_credited_reward_is_its_definition_and_the_replay_relabels_it_as_collection_wrote_it():
    seq = collect_scored(CreditedStyleReward(window_embed, TARGET, WINDOW, scoring="batch", credit=0.5))
    assert seq["next", "done"].sum() >= 3
    reward = seq["next", "style_reward"].reshape(-1)
    expected = by_hand(seq, 0.5)
    assert torch.allclose(reward, expected, atol=1e-5)
    paper = by_hand(seq, 0.0)
    assert (reward - paper).abs().max() > 1e-3  # the credit term is there, and not everywhere zero
    relabel = CreditedStyleReward(window_embed, TARGET, WINDOW, scoring="batch", credit=0.5)
    replayed, observed = relabel.relabel_sequence(seq["observation"], seq["action"], seq["next", "done"])
    assert observed is None and torch.allclose(replayed.reshape(-1), reward, atol=1e-5)


def test_credit_zero_is_the_papers_reward():
    credited = collect_scored(CreditedStyleReward(window_embed, TARGET, WINDOW, scoring="batch", credit=0.0), batches=3)
    paper = collect_scored(StyleReward(window_embed, TARGET, WINDOW, scoring="batch"), batches=3)
    assert torch.equal(credited["action"], paper["action"])
    assert torch.allclose(credited["next", "style_reward"], paper["next", "style_reward"], atol=1e-6)
    assert (paper["next", "style_reward"] > 0).any()


@pytest.mark.parametrize("kwargs", [{"scoring": "step"}, {"scoring": "batch", "agent": 0},
                                    {"scoring": "batch", "credit": -1.0}])
def test_credit_refuses_what_it_cannot_score(kwargs):
    with pytest.raises(ValueError, match="finetune.probe.credit"):
        CreditedStyleReward(window_embed, TARGET, WINDOW, **kwargs)
