"""The four rule-based partner styles (App. C.1): separable by what they do, on fixed seeds."""

from __future__ import annotations

import pytest

from styleshot import StyleshotError
from styleshot.envs.agents import STAY, STYLE_BIASES, RuleAgent, StyleBias, make_style_agent, play_episode, style_report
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


def test_an_unknown_partner_style_gets_one_sentence():
    with pytest.raises(StyleshotError, match=r"^Unknown Overcooked partner style 'smooth': expected one of selfish, cooperative, enjoyable, efficient\.$"):
        make_style_agent("smooth", OvercookedParallelEnv())
