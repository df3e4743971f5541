"""Stage `experts`: one policy per Hopper style by reward shaping (paper App. B).

Each expert is the base policy (found or built through its content key) fine-tuned with SAC on the
env reward plus its style's shaping term (`styleshot.envs.hopper`) for `profile.expert_frames`
frames, warm-started from the base checkpoint (actor, critics, α; a fresh optimiser and buffer;
no random warm-up; with `algo.keep_best`, the better of its evaluations on the shaped reward).
Missing experts are built `profile.expert_jobs` at a time in worker processes. The job's run logs
each expert's return and behaviour statistics on the unshaped env, sampled and in the mode, beside
the base policy's (`expert/<policy>/<view>/<statistic>`), and whether each owns its style by the
margins of `env.statistics` / `env.style_margin` / `env.expert_return_floor` (`expert/<style>/owns`).
"""

from __future__ import annotations

import copy
import functools
import math

import torch
from omegaconf import OmegaConf, open_dict

from styleshot import StyleshotError
from styleshot.algos.checkpoint import load_checkpoint
from styleshot.algos.registry import load_actor
from styleshot.algos.sac import update_starts
from styleshot.config import SACConfig, group_option, register_configs, set_learning_rates, set_sac_warm_start
from styleshot.envs import max_episode_steps
from styleshot.envs.hopper import (CONSTRAINT_KEYS, LOWER_IS_MORE, Z, EpisodeBatch, StatisticReward,
                                   behaviour_statistics, expert_frames_scale)
from styleshot.grading import log_rollout_video
from styleshot.stages import pretrain
from styleshot.store import cache, tracking, workers



def with_sac(cfg):
    """`cfg` with algo=sac: the experts (and so the dataset and discriminators) are SAC fine-tunes
    of the SAC base policy whatever algorithm the job itself trains (a PPO fine-tune reuses them)."""
    if cfg.algo.name == "sac":
        return cfg
    out = copy.deepcopy(cfg)
    with open_dict(out):
        out.algo = group_option("algo", "sac", SACConfig)
    return out


def expert_cfg(cfg, style: str):
    """The prerequisite config of one expert: SAC, `pipeline.seed`, the expert budget (times its shaping's
    `frames_scale`), batch,
    learning rate, learning start, critic warm-up and target entropy (`profile.expert_*`), no random warm-up."""
    cfg = with_sac(cfg)
    ecfg = pretrain.prerequisite_cfg(cfg)
    frames = max(1, round(cfg.profile.expert_frames * expert_frames_scale(cfg.env, style)))
    with open_dict(ecfg):
        ecfg.algo.total_frames = frames
        batch = cfg.profile.expert_frames_per_batch or cfg.algo.frames_per_batch
        ecfg.algo.frames_per_batch = min(batch, frames)
        set_sac_warm_start(ecfg.algo, cfg.profile.expert_learning_starts, cfg.profile.expert_critic_warmup_frames,
                           cfg.profile.expert_target_entropy)
        if cfg.profile.expert_lr is not None:
            set_learning_rates(ecfg.algo.optim, cfg.profile.expert_lr)
    return ecfg


def content_key(cfg, style: str) -> str:
    cfg = with_sac(cfg)
    ecfg = expert_cfg(cfg, style)
    sub = {"style": style, "shaping": OmegaConf.to_container(cfg.env.shaping[style]),
           "algo": OmegaConf.to_container(ecfg.algo, resolve=True), "seed": ecfg.seed}
    if cfg.env.expert_constraint:  # its statistic's target, its multiplier, and the regime it collects in
        sub["shaping"] = {k: cfg.env[k] for k in (*CONSTRAINT_KEYS, "action_regime", "regime_noise")} | \
            {"statistic": cfg.env.statistics[style], "margin": cfg.env.style_margin}
    base = pretrain.content_key(pretrain.prerequisite_cfg(cfg), cfg.pipeline.seed)
    return cache.content_key("experts", sub, [base], cfg.env.name, cfg.profile.name)


class ConstrainedExpert:
    """An expert held to its own statistic (`env.expert_constraint`), with a return floor. SAC on
    env reward + λ / (1 + μ) · a bonus for the statistic: exp(−statistic / the base's) for the three where lower is
    more (in (0, 1]: a step alive always earns it, so ending an episode early never pays, as a penalty would),
    ẋ / the base's for speed. λ > 0 follows each collected batch's statistic: log λ += lr · (statistic / target − 1)
    (for speed, 1 − statistic / target), clipped to [1e-3 · λ₀, max]; it holds while μ > 0, and for the first
    `hold_frames` (learning start and critic warm-up: the actor cannot move the statistic yet). The target is the base's
    statistic moved by `style_margin + expert_constraint_margin` (×(1 − m), or ×(1 + m) for speed), so the expert owns
    its style by more than the margin it is judged by; λ₀ puts the bonus at `expert_constraint_init` of the base's env
    reward per step at the base's statistic. μ ≥ 0 rises with each finished episode whose env return falls short of
    `expert_constraint_return_floor` × the base's, by `expert_constraint_floor_lr` × the relative shortfall, and falls
    as much past it. It collects in the env's action regime, as it is judged. Stands in for
    `reward.training.StyleTraining` in `algos.sac.train_sac`."""

    obs_key, selector, observer, anchor = "observation", None, None, None
    buffer_keys: list = []  # nothing beside the two rewards: the stored style reward stands (`relabel` pays nothing again)

    def __init__(self, statistic: str, reference: float, reward_per_step: float, base_return: float, env_cfg,
                 hold_frames: int = 0):
        self.statistic, self.lower = statistic, LOWER_IS_MORE[statistic]
        self.sign = -1.0 if self.lower else 1.0  # style_reward = sign × the statistic's per-step share
        shift = float(env_cfg.style_margin) + float(env_cfg.expert_constraint_margin)
        self.reference = max(abs(float(reference)), 1e-6)
        self.target = self.reference * (1 - shift if self.lower else 1 + shift)
        self.lr, self.max = float(env_cfg.expert_constraint_lr), float(env_cfg.expert_constraint_max)
        bonus_at_base = math.exp(-1.0) if self.lower else 1.0
        self.multiplier = min(float(env_cfg.expert_constraint_init) * abs(reward_per_step) / bonus_at_base, self.max)
        self.floor = 1e-3 * self.multiplier
        self.return_floor = float(env_cfg.expert_constraint_return_floor) * float(base_return)
        self.floor_lr = float(env_cfg.expert_constraint_floor_lr)
        self.floor_multiplier = 0.0
        self.running: list | None = None  # each env's env return so far in the episode under way
        self.hold_frames, self.frames = int(hold_frames), 0

    def finished_returns(self, batch) -> list[float]:
        """The env returns of the episodes that end in `batch` ([T] or [envs, T]), carried across batches."""
        done, reward = batch["next", "done"].squeeze(-1), batch["next", "env_reward"].squeeze(-1)
        if done.ndim == 1:
            done, reward = done.unsqueeze(0), reward.unsqueeze(0)
        if self.running is None:
            self.running = [0.0] * done.shape[0]
        out = []
        for env, (ends, rewards) in enumerate(zip(done.tolist(), reward.tolist())):
            for end, r in zip(ends, rewards):
                self.running[env] += r
                if end:
                    out.append(self.running[env])
                    self.running[env] = 0.0
        return out

    def start_iteration(self, iteration: int, batch) -> tuple[float, dict]:
        """Update μ from the batch's finished episodes and λ from its statistic; the minibatches' weight λ / (1 + μ)."""
        self.frames += batch.numel()
        returns = self.finished_returns(batch)
        for ret in returns:
            self.floor_multiplier = max(0.0, self.floor_multiplier + self.floor_lr * (1 - ret / max(self.return_floor, 1e-6)))
        value = self.sign * batch["next", "style_reward"].mean().item()
        error = value / self.target - 1 if self.lower else 1 - value / self.target
        if self.floor_multiplier == 0.0 and self.frames > self.hold_frames:
            self.multiplier = min(max(self.multiplier * math.exp(self.lr * error), self.floor), self.max)
        weight = self.multiplier / (1.0 + self.floor_multiplier)
        metrics = {"train/expert_statistic": value, "train/expert_target": self.target,
                   "train/expert_multiplier": self.multiplier, "train/expert_floor_multiplier": self.floor_multiplier,
                   "train/expert_weight": weight, "train/env_reward": batch["next", "env_reward"].mean().item()}
        if returns:
            metrics["train/expert_episode_return"] = sum(returns) / len(returns)
        return weight, metrics

    def state_dict(self) -> dict:
        """λ, μ and the episodes under way: what a resumed build continues from (its targets come from the base again)."""
        return {"multiplier": self.multiplier, "floor_multiplier": self.floor_multiplier, "running": self.running,
                "frames": self.frames}

    def load_state_dict(self, state: dict) -> None:
        self.multiplier = float(state["multiplier"])
        self.floor_multiplier = float(state.get("floor_multiplier", 0.0))
        self.running = state.get("running")
        self.frames = int(state.get("frames", 0))

    def mix(self, env_reward, style_reward, weight: float):
        z = style_reward / self.reference  # −statistic / the base's, or ẋ / the base's
        return env_reward + weight * (torch.exp(z) if self.lower else z)

    def relabel(self, sample) -> None:
        """`StyleTraining.relabel`'s place: the expert's bonus is fixed per step, so a sampled minibatch keeps it."""


def constrained_expert(cfg, style: str, base_policy) -> tuple:
    """The `ConstrainedExpert` of `style` and its env transform, referenced to the base's statistic and env
    reward per step on its own episodes in the regime's sampled view."""
    statistic = cfg.env.statistics[style]
    base = style_statistics(base_policy, cfg.env, cfg.profile.eval_episodes, cfg.seed + CONSTRAINT_SEED)["sampled"]
    per_step = base["return"] / max(base["length"], 1.0)
    hold = update_starts(cfg.algo)[1]
    return ConstrainedExpert(statistic, base[statistic], per_step, base["return"], cfg.env, hold), StatisticReward(statistic)


CONSTRAINT_SEED = 40_000  # the base's reference episodes, away from training, evaluation and collection


def base_checkpoint(cfg):
    """A loader of the base policy's training state, run at most once (only if an expert is missing)."""
    return functools.cache(lambda: load_checkpoint(pretrain.ensure(with_sac(cfg), "checkpoint.pt"), "sac"))


def ensure(cfg, style: str, base=None):
    """The expert policy of `style`: reused by content key, trained from the base policy if missing."""
    base = base or base_checkpoint(cfg)
    ecfg = expert_cfg(cfg, style)

    def build(run, out_dir, resume_state=None):  # a killed build resumes its own training state, not the base's
        init = None if resume_state else base()
        if cfg.env.expert_constraint:
            training, transform = constrained_expert(ecfg, style, pretrain.ensure(with_sac(cfg)))
            result = pretrain.train(ecfg, run, out_dir, resume_state, init_state=init, style=training, style_reward=transform)
        else:
            result = pretrain.train(ecfg, run, out_dir, resume_state, init_state=init, shaping=style)
        log_rollout_video(run, result["actor"], ecfg, None, ecfg.seed + 10_000)  # unshaped, as it is graded
        return result["policy"]

    return cache.ensure(ecfg, "experts", content_key(cfg, style), "policy.pt", build, describe={"expert.style": style},
                        resumable=True)


def ensure_all(cfg) -> dict:
    """Every style's expert, {style: policy path}. When two or more are missing and
    `profile.expert_jobs` > 1, they are built that many at a time, each in a fresh process at one
    thread (two SAC jobs at one thread each nearly double a 2-core machine's throughput); each
    build is seeded by its own config, so the weights are those a one-at-a-time build gives."""
    styles = list(cfg.env.styles)
    keys = [content_key(cfg, style) for style in styles]
    unbuilt = set(cache.missing_keys(cfg, keys))
    missing = [style for style, key in zip(styles, keys) if key in unbuilt]
    jobs = min(int(cfg.profile.expert_jobs), len(missing))
    if jobs > 1 and cfg.tracking.enabled:  # without a store a worker's expert could not be found again
        pretrain.ensure(with_sac(cfg), "checkpoint.pt")  # the base first, once, before the workers need it
        workers.map_in_processes(_ensure_in_worker, [(cfg, style) for style in missing], jobs)
    base = base_checkpoint(cfg)
    return {style: ensure(cfg, style, base) for style in styles}


def _ensure_in_worker(cfg, style: str) -> None:
    """One expert, built in a worker process from the job's (pickled, unresolved) config, at one thread."""
    register_configs()  # the config's resolvers, for its interpolations
    cfg = copy.deepcopy(cfg)
    with open_dict(cfg):
        cfg.threads = 1
    ensure(cfg, style)


VIEWS = {"sampled": "random", "mode": "deterministic"}  # an expert is judged acting both ways


@torch.no_grad()
def style_statistics(policy_path, env_cfg, episodes: int, seed: int) -> dict:
    """Rollouts on the unshaped env, sampled and in the mode (the same start states):
    {view: {return, the four behaviour statistics, torso height}}, means over the episodes."""
    from styleshot.algos.common import seed_everything, view_sampler

    out = {}
    for view, exploration in VIEWS.items():
        seed_everything(seed)
        env = EpisodeBatch(env_cfg, seed=seed, n=episodes)
        actor = load_actor(policy_path, env.action_spec_unbatched, "sac")
        played = env.play(view_sampler(actor, env_cfg, exploration), max_episode_steps(env_cfg), record=True)
        env.close()
        episodes_stats = [{"return": e["return"], "length": float(e["length"]), "height": e["next_observation"][:, Z].mean().item(),
                           **behaviour_statistics(e["action"], e["next_observation"])} for e in played]
        out[view] = {k: sum(e[k] for e in episodes_stats) / len(episodes_stats) for k in episodes_stats[0]}
    return out


def owns_its_style(results: dict, style: str, env_cfg) -> dict:
    """Whether `style`'s expert owns its statistic (`env.statistics`), in each view: the best of the
    experts on it (`leads`), at least `env.style_margin` better than the base (`ratio` to the base),
    at `env.expert_return_floor` × the base's return or more; `owns`: all of them, in both views."""
    stat = env_cfg.statistics[style]
    lower, margin = LOWER_IS_MORE[stat], float(env_cfg.style_margin)
    out, owns = {}, True
    for view in VIEWS:
        mine, base = results[style][view], results["base"][view]
        others = [results[s][view][stat] for s in env_cfg.styles if s != style]
        leads = all(mine[stat] < o if lower else mine[stat] > o for o in others)
        ratio = mine[stat] / base[stat] if base[stat] else float("nan")
        by_margin = ratio <= 1 - margin if lower else ratio >= 1 + margin
        return_ratio = mine["return"] / base["return"] if base["return"] else float("nan")
        keeps = return_ratio >= env_cfg.expert_return_floor
        out |= {f"{view}/leads": float(leads), f"{view}/ratio": ratio, f"{view}/by_margin": float(by_margin),
                f"{view}/return_ratio": return_ratio}
        owns = owns and leads and by_margin and keeps
    return out | {"owns": float(owns)}


def statistics_table(results: dict, env_cfg) -> str:
    """The experts beside the base, each view: return, the four statistics, each expert's own one ÷ the base's."""
    keys = list(results["base"]["sampled"])
    lines = [f"{'policy':9}{'view':>8}" + "".join(f"{k:>14}" for k in keys) + f"{'own ÷ base':>12}{'leads':>7}{'owns':>6}"]
    for name, views in results.items():
        for view, row in views.items():
            if not isinstance(row, dict):
                continue
            extra = ""
            if name != "base":
                verdict = results[name]
                extra = (f"{verdict[f'{view}/ratio']:12.2f}{'yes' if verdict[f'{view}/leads'] else 'no':>7}"
                         f"{'yes' if verdict['owns'] else 'no':>6}")
            lines.append(f"{name:9}{view:>8}" + "".join(f"{row[k]:14.3f}" for k in keys) + extra)
    lines.append(f"An expert owns its style: the best on its statistic ({', '.join(f'{s}: {v}' for s, v in env_cfg.statistics.items())}), "
                 f"{env_cfg.style_margin:.0%} better than the base, at >= {env_cfg.expert_return_floor} x its return, in both views.")
    return "\n".join(lines)


def run(cfg) -> dict:
    """The `stage=experts` job: ensure the four experts and log how each one moves."""
    if cfg.env.name != "hopper":
        raise StyleshotError(f"stage=experts trains Hopper experts by reward shaping; env={cfg.env.name} uses rule-based agents.")
    if cfg.algo.name != "sac":
        raise StyleshotError(f"stage=experts fine-tunes the SAC base policy: use algo=sac, not algo={cfg.algo.name}.")
    results = {}
    with tracking.start_run(cfg, "experts") as run:
        for style, path in ensure_all(cfg).items():
            results[style] = style_statistics(path, cfg.env, cfg.profile.eval_episodes, cfg.seed + 10_000)
        results["base"] = style_statistics(pretrain.ensure(with_sac(cfg)), cfg.env, cfg.profile.eval_episodes,
                                           cfg.seed + 10_000)
        for style in cfg.env.styles:
            results[style] |= owns_its_style(results, style, cfg.env)
        metrics = {}
        for name, views in results.items():
            for view, row in views.items():
                metrics |= {f"expert/{name}/{view}/{k}": v for k, v in row.items()} if isinstance(row, dict) \
                    else {f"expert/{name}/{view}": row}
        metrics["expert/owned"] = float(sum(results[s]["owns"] for s in cfg.env.styles))
        run.log_metrics(metrics, step=0)
    print(statistics_table(results, cfg.env))
    return results

