"""The Overcooked PettingZoo env: the API test, step-for-step parity with the raw `overcooked` env,
its info, the TorchRL wrapper, the planner cache and bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from styleshot import StyleshotError
from styleshot.envs.overcooked import (AGENTS, FIELD, HELD, RECORD_FIELDS, OvercookedParallelEnv, event_types, layouts,
                                       make_overcooked_torchrl, record_fields)

N, S, E, W, STAY, INTERACT = range(6)


@pytest.fixture(autouse=True)
def planner_cache_in_tmp(tmp_path, monkeypatch):
    monkeypatch.setenv("STYLESHOT_CACHE", str(tmp_path / "cache"))


def raw_game(layout: str, horizon: int):
    from overcooked import OvercookedEnv, OvercookedGridworld

    mdp = OvercookedGridworld.from_layout_name(layout)
    return mdp, OvercookedEnv.from_mdp(mdp, horizon=horizon, info_level=0)


def one_soup_by_player_0():
    """cramped_room: player 0 carries three onions to the pot, starts it, fetches a dish, waits at the
    pot (interacting until the soup is in hand) and serves; player 1 stays. Yields joint actions and
    is told each step's info (to know when the soup is picked up)."""
    plan = [N, W, INTERACT, E, N, INTERACT] + [W, INTERACT, E, N, INTERACT] * 2 + [INTERACT]  # three onions, cook
    plan += [W, S, S, INTERACT, N, E, N]  # a dish, back facing the pot
    for a in plan:
        yield a
    while (yield INTERACT)["held"] != HELD.index("soup"):  # told player 0's record fields
        pass
    for a in [S, E, S, INTERACT]:  # to the serving window, deliver
        yield a


def step_both(env, raw_mdp, raw, actions):
    """One joint step in both envs; checks state, encodings and rewards are the package's."""
    from overcooked import Action

    obs, rewards, term, trunc, infos = env.step(dict(zip(AGENTS, actions)))
    _, sparse, done, raw_info = raw.step(tuple(Action.ALL_ACTIONS[a] for a in actions))
    assert env.game_state == raw.state
    encodings = raw_mdp.lossless_state_encoding(raw.state, horizon=raw.horizon)
    for agent, enc in zip(AGENTS, encodings):
        assert np.array_equal(obs[agent], np.asarray(enc, dtype=np.float32).reshape(-1))
        assert rewards[agent] == pytest.approx(sparse + 0.5 * sum(raw_info["shaped_r_by_agent"]))
        assert trunc[agent] == done and term[agent] is False
    fields = {a: record_fields(infos[a]["record"]) for a in AGENTS}
    assert [fields[a]["sparse_reward"] for a in AGENTS] == list(raw_info["sparse_r_by_agent"])
    assert [fields[a]["shaped_reward"] for a in AGENTS] == list(raw_info["shaped_r_by_agent"])
    return sparse, fields, done


@pytest.mark.parametrize("layout", ["cramped_room", "coordination_ring", "forced_coordination"])
def test_random_play_steps_exactly_like_the_raw_env(layout):
    env, (raw_mdp, raw) = OvercookedParallelEnv(layout, horizon=400, shaping_factor=0.5), raw_game(layout, 400)
    env.reset()
    rng = np.random.default_rng(0)
    steps, done = 0, False
    while not done:
        _, _, done = step_both(env, raw_mdp, raw, rng.integers(6, size=2).tolist())
        steps += 1
    assert steps == 400 and env.agents == []


def test_a_scripted_soup_is_delivered_identically_and_its_events_reported():
    env, (raw_mdp, raw) = OvercookedParallelEnv(horizon=400, shaping_factor=0.5), raw_game("cramped_room", 400)
    env.reset()
    script, events = one_soup_by_player_0(), event_types()
    action, total, seen = next(script), 0.0, []
    while True:
        sparse, infos, _ = step_both(env, raw_mdp, raw, [action, STAY])
        total += sparse
        seen.append(infos["player_0"])
        try:
            action = script.send(infos["player_0"])
        except StopIteration:
            break
    assert total == 20  # one soup, delivered by player 0
    last = seen[-1]
    assert last["event_soup_delivery"] == 1 and last["sparse_reward"] == 20
    assert sum(i["event_soup_delivery"] for i in seen) == 1 and sum(i["event_potting_onion"] for i in seen) == 3
    assert sum(i["event_dish_pickup"] for i in seen) == 1 and sum(i["event_soup_pickup"] for i in seen) == 1
    assert seen[1]["blocked"] == 1 and seen[0]["blocked"] == 0  # walked into the onion dispenser; moved
    assert seen[2]["held"] == HELD.index("onion") and last["held"] == HELD.index("nothing")
    assert all(i["collision"] == 0 for i in seen)
    assert (seen[0]["x"], seen[0]["y"], seen[0]["partner_x"], seen[0]["partner_y"]) == (1, 1, 3, 1)
    assert len(RECORD_FIELDS) == 11 + len(events)


def test_a_collision_is_reported_for_both_players_and_blocks_both():
    env = OvercookedParallelEnv()
    env.reset()
    env.step({"player_0": N, "player_1": W})  # p0 (1,2) -> (1,1); p1 (3,1) -> (2,1)
    _, _, _, _, infos = env.step({"player_0": E, "player_1": W})  # they would swap places: both stay
    f = {a: record_fields(infos[a]["record"]) for a in AGENTS}
    assert all(f[a]["collision"] == 1 and f[a]["blocked"] == 1 for a in AGENTS)
    assert (f["player_0"]["x"], f["player_0"]["y"], f["player_1"]["x"], f["player_1"]["y"]) == (1, 1, 2, 1)


def test_it_passes_the_pettingzoo_parallel_api_test():
    from pettingzoo.test import parallel_api_test

    env = OvercookedParallelEnv(horizon=50)
    parallel_api_test(env, num_cycles=120)  # raises on any breach of the API
    assert env.agents == [] and env.game_state.timestep == 50  # it played through to the horizon


def test_observations_are_flat_or_the_package_grid():
    flat, grid = OvercookedParallelEnv(), OvercookedParallelEnv(observation="grid")
    assert flat.observation_space("player_0").shape == (5 * 4 * 26,)
    assert grid.observation_space("player_1").shape == (5, 4, 26)
    assert np.array_equal(flat.reset()[0]["player_1"], grid.reset()[0]["player_1"].reshape(-1))


def test_the_torchrl_env_passes_check_env_specs_and_carries_the_info():
    from torchrl.envs.utils import check_env_specs

    env = make_overcooked_torchrl(seed=0, horizon=30)
    check_env_specs(env)
    rollout = env.rollout(40, break_when_any_done=False)
    assert rollout.shape == (40,) and rollout["player", "observation"].shape == (40, 2, 520)
    done = rollout["next", "done"].squeeze(-1)
    assert done.nonzero().flatten().tolist() == [29]  # the horizon, then an automatic reset
    assert torch.equal(rollout["next", "player", "reward"][:, 0], rollout["next", "player", "reward"][:, 1])  # one team reward
    record = rollout["next", "player", "info", "record"]
    assert record.shape == (40, 2, len(RECORD_FIELDS)) and list(rollout["next", "player", "info"].keys()) == ["record"]
    xy, partner_xy = [FIELD["x"], FIELD["y"]], [FIELD["partner_x"], FIELD["partner_y"]]
    assert torch.equal(record[:, 0, partner_xy], record[:, 1, xy])


def test_batched_games_each_step_like_their_own_single_game():
    """env.num_envs games in one TorchRL env (batch [3]): game k's observations, records and team
    rewards are those of a lone game fed game k's actions, through the automatic reset at the horizon."""
    from torchrl.envs.utils import check_env_specs

    env = make_overcooked_torchrl(seed=0, num_envs=3, horizon=12, shaping_factor=0.5, stagger=False)
    check_env_specs(env)
    assert env.batch_size == (3,) and env.full_action_spec["player", "action"].shape == (3, 2)
    singles = [OvercookedParallelEnv(horizon=12, shaping_factor=0.5) for _ in range(3)]
    for game in singles:
        game.reset()
    actions = torch.as_tensor(np.random.default_rng(1).integers(6, size=(30, 3, 2)))
    td = env.reset()
    for t in range(30):
        td["player", "action"] = actions[t]
        out, td = env.step_and_maybe_reset(td)
        for k, game in enumerate(singles):
            obs, rewards, _, trunc, infos = game.step(dict(zip(AGENTS, actions[t, k].tolist())))
            nxt = out["next", "player"][k]
            assert np.array_equal(nxt["observation"].numpy(), np.stack([obs[a] for a in AGENTS]))
            assert np.array_equal(nxt["info", "record"].numpy(), np.stack([infos[a]["record"] for a in AGENTS]))
            assert nxt["reward"].flatten().tolist() == [rewards[a] for a in AGENTS]
            assert bool(out["next", "done"][k]) == trunc["player_0"] == ((t + 1) % 12 == 0)
            if trunc["player_0"]:
                game.reset()
    assert len({tuple(out["next", "player", "observation"][k].flatten().tolist()) for k in range(3)}) == 3


def test_batched_games_start_out_of_phase_and_then_play_whole_episodes():
    """Game k's first episode is cut after horizon − k·horizon // n steps (the default with n > 1
    games), so a collector batch holds every part of an episode; every later episode is whole."""
    env = make_overcooked_torchrl(seed=0, num_envs=4, horizon=12)
    td, ends = env.reset(), [[] for _ in range(4)]
    for t in range(40):
        td["player", "action"] = torch.randint(6, (4, 2))
        out, td = env.step_and_maybe_reset(td)
        for k in range(4):
            if out["next", "done"][k]:
                ends[k].append(t + 1)
    assert [e[0] for e in ends] == [12, 9, 6, 3]
    assert all(b - a == 12 for e in ends for a, b in zip(e, e[1:])) and all(len(e) >= 3 for e in ends)
    assert out["next", "player", "episode_reward"].shape == (4, 2, 1)
    assert [g.first_cut for g in make_overcooked_torchrl(num_envs=1, horizon=12).base_env.games] == [None]


def test_a_partial_reset_restarts_only_the_flagged_games():
    from tensordict import TensorDict

    env = make_overcooked_torchrl(seed=0, num_envs=3, horizon=50)
    td = env.reset()
    for _ in range(5):
        td["player", "action"] = torch.randint(6, (3, 2))
        td = env.step_and_maybe_reset(td)[1]
    before = td["player", "observation"].clone()
    games = env.base_env.games
    out = env.reset(TensorDict({"_reset": torch.tensor([[False], [True], [False]])}, batch_size=[3]).update(td.clone()))
    assert [g.game_state.timestep for g in games] == [5, 0, 5] and out["step_count"].flatten().tolist() == [5, 0, 5]
    assert torch.equal(out["player", "observation"][[0, 2]], before[[0, 2]])
    fresh = OvercookedParallelEnv(horizon=50).reset()[0]
    assert np.array_equal(out["player", "observation"][1].numpy(), np.stack([fresh[a] for a in AGENTS]))


@pytest.mark.parametrize("bad", [6, -1])
def test_a_torchrl_action_outside_0_to_5_gets_one_sentence_and_steps_nothing(bad):
    env = make_overcooked_torchrl(seed=0, num_envs=2, horizon=20)
    td = env.reset()
    td["player", "action"] = torch.tensor([[0, 1], [4, bad]])
    with pytest.raises(StyleshotError, match=rf"^Overcooked actions must be integers in 0-5, got \[\[0, 1\], \[4, {bad}\]\]\.$"):
        env.step(td)
    assert [g.game_state.timestep for g in env.base_env.games] == [0, 0]


@pytest.mark.parametrize("games", [0, -2, 1.5, True])
def test_a_bad_number_of_games_gets_one_sentence(games):
    with pytest.raises(StyleshotError, match=rf"^env.num_envs must be a positive number of games, got {games}\.$"):
        make_overcooked_torchrl(num_envs=games)


def test_motion_planners_are_cached_in_our_folder_not_in_site_packages(tmp_path):
    import overcooked

    env = OvercookedParallelEnv()
    env.reset()
    env.step({"player_0": N, "player_1": STAY})  # the package builds its motion planner on the first step
    assert (tmp_path / "cache" / "overcooked_planners" / "cramped_room_mp.pkl").is_file()
    assert not list((Path(overcooked.__file__).parent / "data" / "planners").glob("*.pkl"))


def test_every_shipped_layout_is_accepted():
    assert {"cramped_room", "coordination_ring", "asymmetric_advantages", "counter_circuit"} <= set(layouts())


@pytest.mark.parametrize("kwargs, message", [
    ({"layout": "cramped_kitchen"}, "Unknown Overcooked layout 'cramped_kitchen': expected one of asymmetric_advantages,"),
    ({"horizon": 0}, "env.horizon must be a positive number of steps, got 0."),
    ({"horizon": -3}, "env.horizon must be a positive number of steps, got -3."),
])
def test_bad_settings_get_one_sentence(kwargs, message):
    with pytest.raises(StyleshotError) as err:
        OvercookedParallelEnv(**kwargs)
    assert str(err.value).startswith(message)


@pytest.mark.parametrize("action", [6, -1, 2.5, None, "interact"])
def test_an_action_outside_0_to_5_gets_one_sentence(action):
    env = OvercookedParallelEnv()
    env.reset()
    with pytest.raises(StyleshotError, match=r"^The Overcooked action of player_1 must be an integer in 0-5, got "):
        env.step({"player_0": STAY, "player_1": action})
    assert env.game_state.timestep == 0  # nothing was stepped


def test_env_overcooked_composes_into_the_torchrl_env():
    from conftest import compose_cfg
    from styleshot.envs import make_env

    cfg = compose_cfg(["env=overcooked", "env.layout=coordination_ring", "env.horizon=25"])
    assert list(cfg.env.styles) == ["selfish", "cooperative", "enjoyable", "efficient"]
    env = make_env(cfg.env, seed=0, num_envs=1)  # one game (the team's training steps cfg.env.num_envs)
    td = env.rollout(25)
    assert td["next", "done"][-1].item() and td["player", "observation"].shape == (25, 2, 5 * 5 * 26)
    assert td["next", "step_count"][-1].item() == 25 and td["next", "player", "episode_reward"].shape == (25, 2, 1)


@pytest.mark.parametrize("overrides, message", [
    (["env.layout=cramped_kitchen"], "Unknown Overcooked layout 'cramped_kitchen': expected one of"),
    (["env.horizon=0"], "env.horizon must be a positive number of steps, got 0."),
    (["style=smooth"], "Unknown style 'smooth' for this env: expected one of selfish, cooperative, enjoyable, efficient."),
    (["stage=experts", "algo=ppo"], "env=overcooked has no stage=experts: it runs stage=pretrain, collect, discriminator, finetune and evaluate."),
])
def test_bad_overcooked_runs_get_one_sentence_before_anything_runs(tmp_path, overrides, message):
    from conftest import compose_cfg, store_overrides
    from styleshot.run import dispatch

    with pytest.raises(StyleshotError) as err:
        dispatch(compose_cfg(["env=overcooked", "profile=smoke", *store_overrides(tmp_path), *overrides]))
    assert str(err.value).startswith(message) and "\n" not in str(err.value)
    assert not (tmp_path / "mlruns").exists()  # nothing was started


def test_stepping_an_ended_episode_gets_one_sentence():
    env = OvercookedParallelEnv(horizon=2)
    env.reset()
    for _ in range(2):
        env.step({"player_0": STAY, "player_1": STAY})
    with pytest.raises(StyleshotError, match=r"^This Overcooked episode is over \(or was never reset\): call reset\(\) before step\(\)\.$"):
        env.step({"player_0": STAY, "player_1": STAY})
