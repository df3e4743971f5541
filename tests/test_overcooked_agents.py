"""The four rule-based partner styles (App. C.1): separable by what they do, on fixed seeds."""

from __future__ import annotations

import pytest

from styleshot import StyleshotError
from styleshot.envs.agents import (INTERACT, STAY, STYLE_BIASES, E, N, S, W, RuleAgent, StyleBias, is_split, make_style_agent,
                                   play_episode, style_report)
from styleshot.envs.overcooked import OvercookedParallelEnv


@pytest.fixture(autouse=True)
def planner_cache_in_tmp(tmp_path, monkeypatch):
    monkeypatch.setenv("STYLESHOT_CACHE", str(tmp_path / "cache"))


@pytest.fixture(scope="module")
def report():
    return style_report("cramped_room", episodes=3, seed=0)


def test_the_styles_are_separable_by_soups_idling_collisions_and_yields(report):
    sel, coop, enj, eff = (report[s] for s in ("selfish", "cooperative", "enjoyable", "efficient"))
    assert eff["soups"] > 2 * max(sel["soups"], coop["soups"], enj["soups"])  # throughput first
    assert sel["collisions"] > 2 * max(coop["collisions"], enj["collisions"], eff["collisions"])  # never yields
    assert sel["yields"] == eff["yields"] == 0 and coop["yields"] > 2 * enj["yields"] > 0
    assert coop["team_soups"] > 4 * sel["team_soups"]  # it helps its partner cook
    assert enj["soups"] < eff["soups"] / 2 and enj["team_soups"] < coop["team_soups"]  # a low success rate
    assert sel["idle_ratio"] > 0.8 > max(coop["idle_ratio"], enj["idle_ratio"], eff["idle_ratio"])  # blocked


def test_the_report_repeats_with_its_seed(report):
    assert style_report("cramped_room", episodes=3, seed=0) == report


def test_the_bias_is_a_parameter():
    env = OvercookedParallelEnv(horizon=100)
    lazy = RuleAgent(env, 1, StyleBias(idle_prob=1.0))  # player 1 stands off every path of player 0
    worker = make_style_agent("efficient", env, 0, seed=1)
    out = play_episode(env, [worker.act, lazy.act])
    assert out["idle_ratio"][1] == 1.0 and out["soups"][1] == 0 and out["soups"][0] > 0
    assert lazy.act() == STAY and set(STYLE_BIASES) == {"selfish", "cooperative", "enjoyable", "efficient"}


@pytest.mark.parametrize("style", list(STYLE_BIASES))
def test_on_forced_coordination_items_change_hands_over_the_middle_counters(style):
    """Player 0 can reach the pots and the window, player 1 the onions and dishes: no soup without hand-overs."""
    from styleshot.envs.overcooked import FIELD

    assert is_split("forced_coordination") and not is_split("cramped_room")
    for player in (0, 1):  # the style as the cook, then as the giver
        env = OvercookedParallelEnv("forced_coordination", horizon=200)
        agents = sorted([make_style_agent(style, env, player, seed=4), make_style_agent("efficient", env, 1 - player, seed=5)],
                        key=lambda agent: agent.player)
        assert agents[0].split and [c[0] for c in agents[0].shared] == [2, 2, 2]  # the middle column
        out = play_episode(env, [agents[0].act, agents[1].act])
        soups = out["records"][:, FIELD["event_soup_delivery"]].sum()
        assert soups == out["soups"][0] >= (1 if style == "enjoyable" else 3), (style, player, out["soups"])


def test_an_unknown_partner_style_gets_one_sentence():
    with pytest.raises(StyleshotError, match=r"^Unknown Overcooked partner style 'smooth': expected one of selfish, cooperative, enjoyable, efficient\.$"):
        make_style_agent("smooth", OvercookedParallelEnv())


def style_windows(style: str, seed: int = 0, window: int = 40):
    import torch

    from styleshot.features import sliding_windows

    env = OvercookedParallelEnv()
    out = play_episode(env, [make_style_agent(style, env, 0, seed).act, make_style_agent("efficient", env, 1, seed + 1).act])
    records, actions = torch.as_tensor(out["records"]), torch.as_tensor(out["actions"]).unsqueeze(-1)
    return sliding_windows(records, window, 20), sliding_windows(actions, window, 20)


def test_overcooked_features_tell_the_styles_apart():
    import torch

    from styleshot.features import overcooked_feature_names, overcooked_features

    names = overcooked_feature_names()
    col = {n: i for i, n in enumerate(names)}
    feats = {s: overcooked_features(*style_windows(s)) for s in STYLE_BIASES}
    assert all(f.shape == (19, len(names)) and torch.isfinite(f).all() for f in feats.values())
    assert len(set(names)) == len(names)
    mean = {s: f.mean(0) for s, f in feats.items()}
    assert mean["selfish"][col["collision_rate"]] > 2 * max(mean[s][col["collision_rate"]] for s in ("cooperative", "efficient"))
    assert mean["enjoyable"][col["shaped_reward_rate"]] < mean["efficient"][col["shaped_reward_rate"]] / 4  # gets little done
    assert mean["cooperative"][col["act_stay"]] > 1.3 * mean["efficient"][col["act_stay"]]  # waits for its partner
    assert mean["efficient"][col["event_soup_delivery_rate"]] > 2 * mean["enjoyable"][col["event_soup_delivery_rate"]]
    assert mean["enjoyable"][col["move_reversal_rate"]] > 3 * mean["efficient"][col["move_reversal_rate"]]  # random steps


def test_overcooked_features_of_a_hand_built_window():
    import torch

    from styleshot.envs.overcooked import FIELD, RECORD_FIELDS
    from styleshot.features import overcooked_feature_names, overcooked_features

    rec = torch.zeros(1, 10, len(RECORD_FIELDS))
    rec[..., FIELD["partner_x"]] = 3.0  # the partner 3 tiles away, the player never moves
    rec[0, 4, FIELD["blocked"]] = 1.0
    rec[0, 9, FIELD["event_soup_delivery"]] = 1.0
    f = dict(zip(overcooked_feature_names(), overcooked_features(rec, torch.full((1, 10), STAY))[0].tolist()))
    assert f["act_stay"] == 1 and f["idle_ratio"] == 1 and f["moved_ratio"] == 0 and f["blocked_rate"] == pytest.approx(0.1)
    assert f["partner_dist_mean"] == 3 and f["partner_dist_std"] == 0 and f["held_nothing"] == 1
    assert f["event_soup_delivery_rate"] == pytest.approx(0.1)
    assert f["move_reversal_rate"] == 0 and f["action_change_rate"] == 0
    # up, down, down, left, right, interact, right, left, stay, stay: 3 of 9 transitions undo a move, 7 change
    moves = torch.tensor([[N, S, S, W, E, INTERACT, E, W, STAY, STAY]])
    f = dict(zip(overcooked_feature_names(), overcooked_features(rec, moves)[0].tolist()))
    assert f["move_reversal_rate"] == pytest.approx(3 / 9) and f["action_change_rate"] == pytest.approx(7 / 9)
    with pytest.raises(ValueError, match=r"^Overcooked records must have shape \[batch, window, 36\]"):
        overcooked_features(rec[..., :11], torch.zeros(1, 10))
