"""Ratio benchmarks: `python -m styleshot.bench NAME|all [--trials N] [hydra overrides...]`.

Each prints one JSON line {name, value, baseline, ratio, ...}: the median of `--trials` trials
(at least 3), styleshot and its baseline measured interleaved in one process, on the configuration
that training uses (`profile=quick` unless overridden). See DESIGN §6 for the goals.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

CONF = Path(__file__).resolve().parents[1] / "conf"


def compose(overrides: list[str]):
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    from styleshot.config import register_configs

    register_configs()
    with initialize_config_dir(str(CONF), version_base="1.3"):
        return hydra_compose("config", overrides=["profile=quick", "tracking=none", *overrides])


def interleaved(name: str, ours, baseline, trials: int, unit: str, **extra) -> dict:
    """Median rates of `ours()` and `baseline()` (each returns items/s), alternated trial by trial."""
    a, b = [], []
    for _ in range(trials):
        a.append(ours())
        b.append(baseline())
    value, base = statistics.median(a), statistics.median(b)
    return {"name": name, "value": round(value, 2), "baseline": round(base, 2), "ratio": round(value / base, 3),
            "unit": unit, "trials": trials, "threads": torch.get_num_threads(), **extra}


# ------------------------------------------------------------------ sac_update

class CleanRLSoftQ(nn.Module):
    def __init__(self, obs_dim, act_dim, hidden):
        super().__init__()
        self.fc1, self.fc2, self.fc3 = nn.Linear(obs_dim + act_dim, hidden), nn.Linear(hidden, hidden), nn.Linear(hidden, 1)

    def forward(self, x, a):
        x = F.relu(self.fc1(torch.cat([x, a], 1)))
        return self.fc3(F.relu(self.fc2(x)))


class CleanRLActor(nn.Module):
    """CleanRL's sac_continuous_action actor, with the same tanh-Gaussian as styleshot's."""

    def __init__(self, obs_dim, act_dim, hidden, low, high):
        super().__init__()
        self.fc1, self.fc2 = nn.Linear(obs_dim, hidden), nn.Linear(hidden, hidden)
        self.fc_mean, self.fc_logstd = nn.Linear(hidden, act_dim), nn.Linear(hidden, act_dim)
        self.register_buffer("scale", (high - low) / 2.0)
        self.register_buffer("bias", (high + low) / 2.0)

    def get_action(self, x):
        x = F.relu(self.fc2(F.relu(self.fc1(x))))
        mean, log_std = self.fc_mean(x), torch.tanh(self.fc_logstd(x))
        log_std = -5 + 0.5 * (2 - (-5)) * (log_std + 1)
        normal = torch.distributions.Normal(mean, log_std.exp())
        x_t = normal.rsample()
        y_t = torch.tanh(x_t)
        log_prob = normal.log_prob(x_t) - torch.log(self.scale * (1 - y_t.pow(2)) + 1e-6)
        return y_t * self.scale + self.bias, log_prob.sum(1, keepdim=True)


def cleanrl_sac(obs_dim, act_dim, hidden, low, high, lr, gamma=0.99, tau=0.005):
    """A plain-PyTorch SAC update in CleanRL's form (critic, actor and alpha every step)."""
    actor = CleanRLActor(obs_dim, act_dim, hidden, low, high)
    qf1, qf2 = CleanRLSoftQ(obs_dim, act_dim, hidden), CleanRLSoftQ(obs_dim, act_dim, hidden)
    qf1_t, qf2_t = CleanRLSoftQ(obs_dim, act_dim, hidden), CleanRLSoftQ(obs_dim, act_dim, hidden)
    qf1_t.load_state_dict(qf1.state_dict())
    qf2_t.load_state_dict(qf2.state_dict())
    q_opt = torch.optim.Adam(list(qf1.parameters()) + list(qf2.parameters()), lr=lr)
    a_opt = torch.optim.Adam(actor.parameters(), lr=lr)
    target_entropy = -float(act_dim)
    log_alpha = torch.zeros(1, requires_grad=True)
    alpha_opt = torch.optim.Adam([log_alpha], lr=lr)

    def update(obs, act, rew, next_obs, done):
        alpha = log_alpha.exp().item()
        with torch.no_grad():
            next_a, next_logp = actor.get_action(next_obs)
            min_next = torch.min(qf1_t(next_obs, next_a), qf2_t(next_obs, next_a)) - alpha * next_logp
            target = rew + (1 - done) * gamma * min_next
        qf_loss = F.mse_loss(qf1(obs, act), target) + F.mse_loss(qf2(obs, act), target)
        q_opt.zero_grad()
        qf_loss.backward()
        q_opt.step()
        pi, logp = actor.get_action(obs)
        actor_loss = (alpha * logp - torch.min(qf1(obs, pi), qf2(obs, pi))).mean()
        a_opt.zero_grad()
        actor_loss.backward()
        a_opt.step()
        with torch.no_grad():
            _, logp = actor.get_action(obs)
        alpha_loss = (-log_alpha.exp() * (logp + target_entropy)).mean()
        alpha_opt.zero_grad()
        alpha_loss.backward()
        alpha_opt.step()
        with torch.no_grad():
            for net, tgt in ((qf1, qf1_t), (qf2, qf2_t)):
                for p, tp in zip(net.parameters(), tgt.parameters()):
                    tp.data.copy_(tau * p.data + (1 - tau) * tp.data)

    return update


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
                         lr=cfg.algo.optim.lr, gamma=cfg.algo.gamma)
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


# ------------------------------------------------------------------ collector

def bench_collector(cfg, trials: int, frames: int = 2000) -> dict:
    """styleshot's Collector (training env and actor) vs the fastest plain gymnasium vector loop."""
    import gymnasium as gym
    from hydra.utils import instantiate

    from styleshot.algos.sac import make_collection_policy, make_sac_actor
    from styleshot.envs import make_env
    from styleshot.envs.hopper import gym_kwargs
    from torchrl.modules import TanhNormal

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
                    loc, scale = net(torch.as_tensor(obs, dtype=torch.float32))
                    action = TanhNormal(loc, scale, low=low, high=high).sample()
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


# ------------------------------------------------------------------ discriminator

def style_windows(n: int, features: int, classes: int = 4, separation: float = 6.0, seed: int = 0):
    """Synthetic standardised windows (float32 X [n, features], labels y): `classes` Gaussian clusters
    of unit noise whose means lie `separation` noise stds apart on average (6: clusters overlap a
    little, a pairwise Bayes error near 0.1%)."""
    import numpy as np

    rng = np.random.default_rng(seed)
    means = rng.normal(size=(classes, features))
    means *= separation / np.linalg.norm(means[:, None] - means[None], axis=-1)[np.triu_indices(classes, 1)].mean()
    y = rng.integers(classes, size=n)
    X = means[y] + rng.normal(size=(n, features))
    return ((X - X.mean(0)) / X.std(0)).astype(np.float32), y


def _discriminator_windows(cfg, windows, separation):
    """Hopper-width `style_windows` and a maker of unfitted `cfg.discriminator` estimators."""
    from styleshot.discriminator import make_discriminator
    from styleshot.features import HOPPER_FEATURE_NAMES

    def make():
        return make_discriminator(cfg.discriminator.name, random_state=0, **dict(cfg.discriminator.params))

    return (*style_windows(windows, len(HOPPER_FEATURE_NAMES), separation=separation), make)


def bench_discriminator_infer(cfg, trials: int, windows: int = 8000, calls: int = 500,
                              separation: float = 6.0) -> dict:
    """Compiled `transform` vs sklearn `predict_proba`, one window per call (the reward path's B=1),
    windows/s, on `cfg.discriminator` fitted on `style_windows`."""
    from threadpoolctl import threadpool_limits

    from styleshot.discriminator.compiled import compile_discriminator

    X, y, make = _discriminator_windows(cfg, windows, separation)
    with threadpool_limits(cfg.threads or None):
        est = make().fit(X, y)
    compiled = compile_discriminator(est)
    held_out = style_windows(calls, X.shape[1], separation=separation, seed=1)[0]
    rows = [held_out[i:i + 1] for i in range(calls)]
    tensors = [torch.as_tensor(row) for row in rows]

    def ours():
        t = time.perf_counter()
        for x in tensors:
            compiled.transform(x)
        return len(tensors) / (time.perf_counter() - t)

    def baseline():
        t = time.perf_counter()
        for x in rows:
            est.predict_proba(x)
        return len(rows) / (time.perf_counter() - t)

    ours(), baseline()  # warm-up
    return interleaved("discriminator_infer", ours, baseline, trials, "windows/s",
                       discriminator=cfg.discriminator.name, windows=windows, features=X.shape[1],
                       classes=len(est.classes_), separation=separation, batch=1,
                       balls=len(getattr(est, "ball_centers_", [])), forest_nodes=compiled.forest.n_nodes,
                       forest_depth=compiled.forest.depth)


def bench_discriminator_fit(cfg, trials: int, windows: int = 8000, separation: float = 6.0) -> dict:
    """Fit time of `cfg.discriminator` vs sklearn's RandomForestClassifier(n_estimators=100) on the
    same `style_windows`, both under `threads` BLAS/OpenMP threads. Value and baseline are ms per fit
    (not rates), so `ratio` = our fit time / the forest's: DESIGN's goal is ratio <= 3."""
    from sklearn.ensemble import RandomForestClassifier
    from threadpoolctl import threadpool_limits

    X, y, make = _discriminator_windows(cfg, windows, separation)

    def fit_ms(estimator):
        t = time.perf_counter()
        with threadpool_limits(cfg.threads or None):
            estimator.fit(X, y)
        return (time.perf_counter() - t) * 1e3

    return interleaved("discriminator_fit", lambda: fit_ms(make()),
                       lambda: fit_ms(RandomForestClassifier(n_estimators=100, random_state=0)), trials, "ms/fit",
                       discriminator=cfg.discriminator.name, windows=windows, features=X.shape[1],
                       separation=separation)


# ------------------------------------------------------------------ reward_overhead

def synthetic_style_model(cfg, windows: int = 8000):
    """A `StyleDiscriminator` of `cfg.discriminator` fitted on `style_windows`, whose standardiser is
    fitted on real Hopper windows of a random policy: the reward path's full cost on real input."""
    from threadpoolctl import threadpool_limits

    from styleshot.discriminator.model import StyleDiscriminator, window_features
    from styleshot.envs import make_env
    from styleshot.features import Standardizer, sliding_windows

    X, y, make = _discriminator_windows(cfg, windows, separation=6.0)
    with threadpool_limits(cfg.threads or None):
        est = make().fit(X, y)
    env = make_env(cfg.env, seed=0, num_envs=1)
    td = env.rollout(400, break_when_any_done=False)
    env.close()
    L = cfg.reward.window
    feats = window_features("hopper", sliding_windows(td["observation"], L), sliding_windows(td["action"], L))
    return StyleDiscriminator(est, Standardizer().fit(feats), "hopper", list(cfg.env.styles), L, cfg.discriminator.name)


def bench_reward_overhead(cfg, trials: int, frames: int = 2000, discriminator: str | None = None,
                          windows: int = 8000) -> dict:
    """Collection env-steps/s with StyleReward ÷ without, at the fine-tune's batch (`finetune.
    frames_per_batch`), same actor and env count, scoring as training does (`reward.scoring`). `--discriminator DIR` uses a saved discriminator
    (e.g. one downloaded from a `stage=discriminator` run) instead of `synthetic_style_model`."""
    from hydra.utils import instantiate

    from styleshot.algos.sac import make_collection_policy, make_sac_actor
    from styleshot.discriminator.model import StyleDiscriminator
    from styleshot.envs import make_env
    from styleshot.reward import StyleReward

    from omegaconf import open_dict

    model = StyleDiscriminator.load(discriminator, env="hopper") if discriminator else synthetic_style_model(cfg, windows)
    target = [1.0] * len(cfg.env.styles)
    env_cfg = cfg.env.copy()
    with open_dict(env_cfg):  # an untrained actor falls within ~30 steps: never fill a 40-step window
        env_cfg.terminate_when_unhealthy = False
    plain = make_env(env_cfg, seed=0)
    transform = StyleReward(model.embed, target, cfg.reward.window, scoring=cfg.reward.scoring)
    styled = make_env(env_cfg, seed=0, style_reward=transform)
    filled = []
    actor = make_sac_actor(11, plain.action_spec_unbatched, cfg.algo.hidden_sizes)
    actor(plain.reset())
    fpb = int(cfg.finetune.frames_per_batch)

    def rate(env):
        collector = instantiate(cfg.algo.collector, total_frames=-1, init_random_frames=0, frames_per_batch=fpb)(
            create_env_fn=env, policy=make_collection_policy(actor))
        batches = iter(collector)
        next(batches)  # warm-up (and fills the style window)

        def run():
            t, done = time.perf_counter(), 0
            while done < frames:
                batch = next(batches)
                done += batch.numel()
                if "style_vector" in batch["next"].keys():
                    if transform.scoring == "batch":
                        transform.score_batch(batch)  # part of the cost: the trainer does it per batch
                    filled.append((batch["next", "style_vector"].sum(-1) > 0).float().mean().item())
            return done / (time.perf_counter() - t)
        return run

    result = interleaved("reward_overhead", rate(styled), rate(plain), trials, "env steps/s",
                         frames_per_batch=fpb, num_envs=int(cfg.env.num_envs), discriminator=model.name,
                         balls=len(getattr(model.estimator, "ball_centers_", [])),
                         source=discriminator or "synthetic", scoring=transform.scoring)
    result["scored_fraction"] = round(statistics.fmean(filled), 3)  # steps whose window was full
    return result


# ------------------------------------------------------------------ overcooked_env

def bench_overcooked_env(cfg, trials: int, steps: int = 8000) -> dict:
    """The TorchRL-wrapped PettingZoo Overcooked env (`env.num_envs` games stepped in lockstep) vs
    the raw `overcooked` env stepping one game and computing the package's lossless encoding for both
    players, in game steps/s, on the same random joint actions."""
    import numpy as np
    from overcooked import Action, OvercookedEnv

    from styleshot.envs import make_env
    from styleshot.envs.overcooked import pettingzoo_env

    env_cfg = cfg.env if cfg.env.name == "overcooked" else compose(["env=overcooked"]).env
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


BENCHES = {"sac_update": bench_sac_update, "collector": bench_collector,
           "discriminator_infer": bench_discriminator_infer, "discriminator_fit": bench_discriminator_fit,
           "reward_overhead": bench_reward_overhead, "overcooked_env": bench_overcooked_env}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m styleshot.bench", description=__doc__.splitlines()[0])
    parser.add_argument("name", choices=[*BENCHES, "all"])
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--discriminator", help="reward_overhead: a saved StyleDiscriminator folder to time")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. env.num_envs=8")
    args = parser.parse_intermixed_args(sys.argv[1:] if argv is None else argv)
    if args.trials < 3:
        parser.error("--trials must be at least 3 (the median of 3 or more trials)")
    cfg = compose(args.overrides)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    for name in BENCHES if args.name == "all" else [args.name]:
        extra = {"discriminator": args.discriminator} if name == "reward_overhead" else {}
        print(json.dumps(BENCHES[name](cfg, args.trials, **extra)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
