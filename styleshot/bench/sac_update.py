"""Updates/s of styleshot's TorchRL SAC update vs the same update in CleanRL's plain-PyTorch form."""

from __future__ import annotations

import time

import torch

from styleshot.bench.harness import interleaved
from styleshot.bench.cleanrl import cleanrl_sac


def bench_sac_update(cfg, trials: int, updates: int = 200, fill: int = 5000) -> dict:
    from styleshot.algos.sac import BUFFER_KEYS, make_sac, sac_update
    from styleshot.envs import make_env

    torch.manual_seed(0)
    env = make_env(cfg.env, seed=0)
    actor, loss, target_updater, optim, buffer = make_sac(cfg.algo, env)

    buffer.extend(env.rollout(fill, break_when_any_done=False).select(*BUFFER_KEYS))
    samples = [buffer.sample() for _ in range(updates)]
    spec = actor.spec["action"]
    update = cleanrl_sac(11, spec.shape[-1], cfg.algo.hidden_sizes[0], spec.space.low, spec.space.high,
                         q_lr=cfg.algo.optim.critic_lr, policy_lr=cfg.algo.optim.actor_lr,
                         alpha_lr=cfg.algo.optim.alpha_lr, gamma=cfg.algo.gamma)
    plain = [(s["observation"], s["action"], s["next", "reward"], s["next", "observation"],
              s["next", "terminated"].float()) for s in samples]

    def ours():
        t = time.perf_counter()
        for s in samples:
            sac_update(loss, optim, target_updater, s, cfg.algo.max_grad_norm)
        return len(samples) / (time.perf_counter() - t)

    def baseline():
        t = time.perf_counter()
        for args in plain:
            update(*args)
        return len(plain) / (time.perf_counter() - t)

    ours(), baseline()  # warm-up
    return interleaved("sac_update", ours, baseline, trials, "updates/s", batch=cfg.algo.batch_size,
                       hidden=list(cfg.algo.hidden_sizes))
