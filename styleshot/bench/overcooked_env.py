"""Game steps/s of the TorchRL-wrapped PettingZoo Overcooked env vs the raw `overcooked` game."""

from __future__ import annotations

import time

import torch

from styleshot.bench.harness import interleaved
from styleshot.config import compose


def bench_overcooked_env(cfg, trials: int, steps: int = 8000) -> dict:
    """The TorchRL-wrapped PettingZoo Overcooked env (`env.num_envs` games stepped in lockstep) vs
    the raw `overcooked` env stepping one game and computing the package's lossless encoding for both
    players, in game steps/s, on the same random joint actions."""
    import numpy as np
    from overcooked import Action, OvercookedEnv

    from styleshot.envs import make_env
    from styleshot.envs.overcooked import pettingzoo_env

    # the team's training count (the profile's: 250 at quick and paper, 8 at smoke), or env=overcooked env.num_envs=N
    env_cfg = cfg.env if cfg.env.name == "overcooked" else compose(["env=overcooked", f"profile={cfg.profile.name}"]).env
    env = make_env(env_cfg, seed=0)
    games = env.batch_size.numel()  # 1 for one game (batch size [])
    calls = max(1, steps // games)  # TorchRL steps per trial, each advancing every game
    actions = torch.as_tensor(np.random.default_rng(0).integers(6, size=(calls * games, 2)))
    batched = actions.reshape(calls, *env.batch_size, 2)
    td = env.reset()
    mdp = pettingzoo_env(env).mdp  # the same MDP, driven directly
    joint = [tuple(Action.ALL_ACTIONS[a] for a in row) for row in actions.tolist()]

    def ours():
        nonlocal td
        t = time.perf_counter()
        for a in batched:
            td.set(("player", "action"), a)
            td = env.step_and_maybe_reset(td)[1]
        return calls * games / (time.perf_counter() - t)

    raw = OvercookedEnv.from_mdp(mdp, horizon=int(env_cfg.horizon), info_level=0)

    def baseline():
        t = time.perf_counter()
        for ja in joint:
            if raw.is_done():
                raw.reset(regen_mdp=False)
            raw.step(ja)
            mdp.lossless_state_encoding(raw.state, horizon=raw.horizon)
        return len(joint) / (time.perf_counter() - t)

    ours(), baseline()  # warm-up: motion planners, caches
    return interleaved("overcooked_env", ours, baseline, trials, "game steps/s", layout=env_cfg.layout,
                       horizon=int(env_cfg.horizon), games_per_env=games)
