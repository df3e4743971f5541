"""Env steps/s of styleshot's Collector vs the faster plain gymnasium vector loop (sync or async) that
draws its actions as CleanRL does, from the same network."""

from __future__ import annotations

import time

import torch

from styleshot.bench.cleanrl import cleanrl_sample
from styleshot.bench.harness import interleaved


def bench_collector(cfg, trials: int, frames: int = 2000) -> dict:
    """styleshot's Collector (training env and actor) vs the fastest plain gymnasium vector loop."""
    import gymnasium as gym
    from hydra.utils import instantiate

    from styleshot.algos.sac import make_collection_policy, make_sac_actor
    from styleshot.envs import make_env
    from styleshot.envs.hopper import gym_kwargs

    n = int(cfg.env.num_envs)
    env = make_env(cfg.env, seed=0)
    spec = env.action_spec_unbatched
    actor = make_sac_actor(11, spec, cfg.algo.hidden_sizes)
    actor(env.reset())
    fpb = cfg.algo.frames_per_batch
    policy = make_collection_policy(actor)  # what train_sac collects with
    collector = instantiate(cfg.algo.collector, total_frames=-1, init_random_frames=0)(create_env_fn=env, policy=policy)
    batches = iter(collector)
    net = actor.module[0].module  # the same MLP + NormalParamExtractor, called directly
    low, high = spec.space.low, spec.space.high

    def ours():
        t, done = time.perf_counter(), 0
        while done < frames:
            done += next(batches).numel()
        return done / (time.perf_counter() - t)

    def plain_loop(vec):
        obs, _ = vec.reset(seed=0)

        def run():
            nonlocal obs
            t = time.perf_counter()
            with torch.no_grad():
                for _ in range(frames // n):
                    action = cleanrl_sample(*net(torch.as_tensor(obs, dtype=torch.float32)), low, high)
                    obs, *_ = vec.step(action.numpy())
            return (frames // n) * n / (time.perf_counter() - t)
        return run

    kwargs = gym_kwargs(cfg.env)
    make = lambda: gym.make(cfg.env.gym_id, **kwargs)  # noqa: E731
    loops = {"sync": plain_loop(gym.vector.SyncVectorEnv([make] * n))}
    if n > 1:
        loops["async"] = plain_loop(gym.vector.AsyncVectorEnv([make] * n))
    ours()
    fastest = max(loops, key=lambda k: loops[k]())  # pick the faster plain loop once, then measure it
    result = interleaved("collector", ours, loops[fastest], trials, "env steps/s", num_envs=n,
                         frames_per_batch=fpb, baseline_loop=fastest)
    collector.shutdown()
    return result
