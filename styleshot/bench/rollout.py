"""Env steps/s of styleshot's evaluation (`evaluate_policy` on a Hopper `EpisodeBatch`) vs a plain gymnasium
vector loop with one batched call of the same network a step, both playing each env's first episode."""

from __future__ import annotations

import time

import numpy as np
import torch

from styleshot.bench.harness import interleaved


def bench_rollout(cfg, trials: int) -> dict:
    """`profile.eval_episodes` Hopper episodes side by side, mode actions, episodes that run to the step limit
    as a competent base's do (`terminate_when_unhealthy=false` here: a fresh actor falls at once)."""
    import gymnasium as gym
    from omegaconf import open_dict

    from styleshot.algos.common import evaluate_policy
    from styleshot.algos.sac import make_sac_actor
    from styleshot.envs import make_eval_env, max_episode_steps
    from styleshot.envs.hopper import gym_kwargs

    env_cfg = cfg.env.copy()
    with open_dict(env_cfg):
        env_cfg.terminate_when_unhealthy = False
    n, steps = int(cfg.profile.eval_episodes), max_episode_steps(env_cfg)
    batch = make_eval_env(env_cfg, seed=0, episodes=n)
    torch.manual_seed(0)
    actor = make_sac_actor(11, batch.action_spec_unbatched, cfg.algo.hidden_sizes)
    net = actor.module[0].module  # the same MLP + NormalParamExtractor, called directly
    vec = gym.vector.SyncVectorEnv([lambda: gym.make(env_cfg.gym_id, **gym_kwargs(env_cfg))] * n,
                                   autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    vec.reset(seed=0)

    def ours():
        t = time.perf_counter()
        played = evaluate_policy(actor, batch, n, steps)["eval/episode_length"] * n
        return played / (time.perf_counter() - t)

    def plain_loop():
        obs, _ = vec.reset()
        live, played = np.ones(n, dtype=bool), 0
        t = time.perf_counter()
        with torch.no_grad():
            for _ in range(steps):
                obs, _, terminated, truncated, _ = vec.step(torch.tanh(net(torch.as_tensor(obs, dtype=torch.float32))[0]).numpy())
                played += int(live.sum())
                live &= ~(terminated | truncated)
                if not live.any():
                    break
        return played / (time.perf_counter() - t)

    ours(), plain_loop()  # warm-up
    result = interleaved("rollout", ours, plain_loop, trials, "env steps/s", episodes=n, episode_steps=steps)
    batch.close()
    vec.close()
    return result
