"""stage=pretrain env=overcooked algo=ppo: the multi-agent branch of the PPO loop, at smoke budgets."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from conftest import SMOKE, client_for, compose_cfg, runs_by_stage, store_overrides
from styleshot.algos.checkpoint import load_checkpoint
from styleshot.run import dispatch


def pretrain(tmp, overrides):
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp)
        mp.setenv("STYLESHOT_LAUNCH_DIR", str(tmp))
        mp.setenv("STYLESHOT_CACHE", str(tmp / "cache"))
        cfg = compose_cfg(["stage=pretrain", "env=overcooked", "algo=ppo", *SMOKE, *store_overrides(tmp), *overrides])
        result = dispatch(cfg)
    (run,) = runs_by_stage(client_for(tmp))["pretrain"]
    history = lambda key: np.array([m.value for m in sorted(client_for(tmp).get_metric_history(run.info.run_id, key),  # noqa: E731
                                                            key=lambda m: m.step)])
    return cfg, result, run, history


def test_the_team_learns_to_earn_shaped_reward(tmp_path):
    """16,000 frames of 100-step episodes at a constant shaping factor, eight games stepped in
    lockstep (measured: the shaped reward per episode goes from 1.9 in the first quarter of training
    to 4.6 in the last; one game at a time: 2.5 to 4.7, at 0.43 of the frames/s)."""
    cfg, result, run, history = pretrain(tmp_path, ["env.horizon=100", "algo.shaping_anneal_frames=null",
                                                    "algo.total_frames=16000", "env.num_envs=8"])
    shaped = history("train/shaped_reward_per_episode")
    quarter = len(shaped) // 4
    assert len(shaped) == 20 and shaped[-quarter:].mean() > 1.4 * shaped[:quarter].mean()
    assert "train/shaping_factor" not in run.data.metrics
    policy = load_checkpoint(result["policy"], "ppo")
    assert policy["obs_dim"] == 5 * 4 * 26 and policy["act_dim"] == 6
    assert {"eval/return", "train/episode_return", "train/delivery_reward_per_episode"} <= set(run.data.metrics)


def test_the_team_trains_on_the_profiles_games_and_the_fine_tune_on_its_own():
    """The team's batched games (issue 15's fast path) are the profile's; the player-0 fine-tune steps
    finetune.num_envs (1), and a team trained at another count is another base (its content key)."""
    from styleshot.stages import pretrain
    from styleshot.stages.finetune_setup import finetune_cfg

    smoke = compose_cfg(["env=overcooked", "algo=ppo", "profile=smoke"])
    assert smoke.env.num_envs == smoke.profile.budget.overcooked_ppo.num_envs == 8
    assert finetune_cfg(smoke).env.num_envs == 1 and finetune_cfg(smoke).algo.frames_per_batch == 200
    fast = compose_cfg(["env=overcooked", "algo=ppo", "profile=quick"])
    assert fast.env.num_envs == fast.profile.budget.overcooked_ppo.num_envs == 250
    assert fast.algo.frames_per_batch % 250 == 0 and finetune_cfg(fast).env.num_envs == 1
    paper = compose_cfg(["env=overcooked", "algo=ppo", "profile=paper"])
    assert paper.env.num_envs == 250 and paper.algo.frames_per_batch % 250 == 0
    one = compose_cfg(["env=overcooked", "algo=ppo", "profile=quick", "profile.budget.overcooked_ppo.num_envs=1"])
    assert one.env.num_envs == 1
    assert compose_cfg(["env=overcooked", "algo=ppo", "profile=quick", "env.num_envs=10"]).env.num_envs == 10  # the command line wins
    assert pretrain.content_key(fast, 42) != pretrain.content_key(one, 42)
    hopper = compose_cfg(["env=hopper", "profile=quick"])
    assert hopper.env.num_envs == 1 and finetune_cfg(hopper).env.num_envs == 1


def test_per_agent_parameters_and_the_shaping_anneal(tmp_path):
    cfg, result, run, history = pretrain(tmp_path, ["algo.share_params=false", "algo.centralised_critic=false",
                                                    "algo.total_frames=1600"])
    assert history("train/shaping_factor").tolist() == pytest.approx([0.5, 0.0])  # linear to 0 over training
    actor = load_checkpoint(result["policy"], "ppo")["actor"]
    weights = [v for k, v in actor.items() if k.endswith("weight")]
    assert weights and all(w.shape[0] == 2 for w in weights)  # one set of weights per chef
    assert not torch.equal(weights[0][0], weights[0][1])


def test_a_team_evaluation_plays_one_game_and_leaves_the_training_as_it_was(tmp_path):
    """The team's evaluations play `algo.eval_episodes` (1) games: from the layout's fixed start the mode
    policy plays the same game every time (three games: return_std 0), and a team evaluated on one game
    trains to the same weights, with the same eval/return, as one evaluated on the profile's three."""
    from styleshot.algos.common import eval_episodes

    quick = compose_cfg(["env=overcooked", "algo=ppo", "profile=quick"])
    assert quick.algo.eval_episodes == eval_episodes(quick) == 1 and quick.profile.eval_episodes == 10
    hopper = compose_cfg(["env=hopper", "algo=ppo", "profile=quick"])
    assert hopper.algo.eval_episodes is None and eval_episodes(hopper) == 10
    runs = {}
    for games in ("1", "null"):
        (tmp_path / games).mkdir()
        _, result, run, history = pretrain(tmp_path / games, ["algo.total_frames=2400", "profile.eval_every_frames=800",
                                                              "profile.eval_episodes=3", f"algo.eval_episodes={games}"])
        runs[games] = (load_checkpoint(result["policy"], "ppo")["actor"], history("eval/return"),
                       history("eval/return_std"))
    (one, one_returns, _), (three, three_returns, three_std) = runs["1"], runs["null"]
    assert len(three_returns) == 3 and three_std.tolist() == [0.0] * 3
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from styleshot.algos.ppo import load_team_actor
    from styleshot.envs import make_env

    env = make_env(quick.env, seed=7, num_envs=1)
    actor = load_team_actor(result["policy"], env)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        games = [env.rollout(400, actor, break_when_any_done=True)["player", "action"] for _ in range(2)]
    assert torch.equal(games[0], games[1]) and games[0].unique().numel() > 1  # the same game, and the chefs move
    assert one_returns.tolist() == three_returns.tolist()
    assert one.keys() == three.keys() and all(torch.equal(one[k], three[k]) for k in one)


def test_overcooked_needs_ppo():
    from styleshot import StyleshotError

    with pytest.raises(StyleshotError, match=r"^env=overcooked trains with algo=ppo \(a team of discrete-action agents\), not algo=sac\.$"):
        dispatch(compose_cfg(["stage=pretrain", "env=overcooked", "algo=sac", *SMOKE]))


def test_env_algo_picks_the_overcooked_ppo_settings_and_leaves_hopper_alone():
    team = compose_cfg(["env=overcooked", "algo=ppo", "profile=quick"])
    assert team.algo.total_frames == team.profile.budget.overcooked_ppo.total_frames == 600_000
    assert team.algo.optim.lr == 1e-3 and team.algo.shaping_anneal_frames == 600_000 and team.algo.share_params
    hopper = compose_cfg(["env=hopper", "algo=ppo", "profile=quick"])
    assert hopper.algo.total_frames == hopper.profile.budget.ppo.total_frames and hopper.algo.optim.lr == 3e-4
    assert hopper.algo.shaping_anneal_frames is None
    override = compose_cfg(["env=overcooked", "algo=ppo", "algo.optim.lr=5e-4"])  # the command line still wins
    assert override.algo.optim.lr == 5e-4


def test_a_shared_team_splits_into_agents_and_only_player_0_learns():
    from tensordict import TensorDict

    from styleshot.algos.common import per_agent_weights
    from styleshot.algos.ppo import make_team_actor, train_only_agent
    from styleshot.envs.overcooked import make_overcooked_torchrl

    env = make_overcooked_torchrl(seed=0)
    shared = make_team_actor(520, 6, 2, "player", [16, 16], True, env.full_action_spec_unbatched)
    split = make_team_actor(520, 6, 2, "player", [16, 16], False, env.full_action_spec_unbatched)
    split.load_state_dict(per_agent_weights(shared.state_dict(), 2))
    obs = TensorDict({"player": TensorDict({"observation": torch.rand(8, 2, 520)}, [8, 2])}, [8])
    logits = lambda actor: actor.module[0](obs.clone())["player", "logits"]  # noqa: E731
    assert torch.allclose(logits(shared), logits(split), atol=1e-6)  # both chefs start as the shared policy
    train_only_agent(split, 0, 2)
    before = {k: v.clone() for k, v in split.state_dict().items()}
    optim = torch.optim.Adam(split.parameters(), lr=1e-2)
    logits(split).square().sum().backward()
    optim.step()
    after = split.state_dict()
    weights = [k for k in after if k.endswith("weight")]
    assert all(not torch.equal(after[k][0], before[k][0]) for k in weights)  # player 0 learned
    assert all(torch.equal(after[k][1], before[k][1]) for k in weights)  # the partner did not
