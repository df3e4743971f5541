"""Stage `experts`: one policy per Hopper style by reward shaping (paper App. B).

Each expert is the base policy (found or built through its content key) fine-tuned with SAC on the
env reward plus its style's shaping term (`styleshot.envs.hopper`) for `profile.expert_frames`
frames, warm-started from the base checkpoint (actor, critics, α; a fresh optimiser and buffer;
no random warm-up; with `algo.keep_best`, the better of its evaluations on the shaped reward).
Missing experts are built `profile.expert_jobs` at a time in worker processes. The job's run logs
each expert's return and style statistics, measured on the unshaped env with sampled actions (as
the dataset is collected), beside the base policy's, and whether each expert leads the others on
its own statistic (`expert/<style>/leads`).
"""

from __future__ import annotations

import contextlib
import copy
import functools
import multiprocessing
import operator
from concurrent.futures import ProcessPoolExecutor

import torch
from omegaconf import OmegaConf, open_dict

from styleshot import StyleshotError
from styleshot.algos.checkpoint import load_checkpoint
from styleshot.algos.registry import load_actor
from styleshot.config import SACConfig, group_option, register_configs, set_learning_rates, set_sac_warm_start
from styleshot.envs import make_env, max_episode_steps
from styleshot.envs.hopper import ANGLE, X_VEL, Z
from styleshot.grading import log_rollout_video
from styleshot.interrupts import catch_interrupts
from styleshot.stages import pretrain
from styleshot.store import cache, tracking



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
    """The prerequisite config of one expert: SAC, `pipeline.seed`, the expert budget, batch,
    learning rate, learning start, critic warm-up and target entropy (`profile.expert_*`), no random warm-up."""
    cfg = with_sac(cfg)
    ecfg = pretrain.prerequisite_cfg(cfg)
    with open_dict(ecfg):
        ecfg.algo.total_frames = cfg.profile.expert_frames
        batch = cfg.profile.expert_frames_per_batch or cfg.algo.frames_per_batch
        ecfg.algo.frames_per_batch = min(batch, cfg.profile.expert_frames)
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
    base = pretrain.content_key(pretrain.prerequisite_cfg(cfg), cfg.pipeline.seed)
    return cache.content_key("experts", sub, [base], cfg.env.name, cfg.profile.name)


def base_checkpoint(cfg):
    """A loader of the base policy's training state, run at most once (only if an expert is missing)."""
    return functools.cache(lambda: load_checkpoint(pretrain.ensure(with_sac(cfg), "checkpoint.pt"), "sac"))


def ensure(cfg, style: str, base=None):
    """The expert policy of `style`: reused by content key, trained from the base policy if missing."""
    base = base or base_checkpoint(cfg)
    ecfg = expert_cfg(cfg, style)

    def build(run, out_dir, resume_state=None):  # a killed build resumes its own training state, not the base's
        result = pretrain.train(ecfg, run, out_dir, resume_state, init_state=None if resume_state else base(), shaping=style)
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
        with spawnable():
            pool = ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn"), initializer=catch_interrupts)
            try:
                list(pool.map(_ensure_in_worker, [cfg] * len(missing), missing))
            except BaseException:  # a failed build, Ctrl-C or SIGTERM: stop the other workers, their runs end KILLED
                for process in list(pool._processes.values()):
                    process.terminate()
                raise
            finally:
                pool.shutdown(wait=True, cancel_futures=True)
    base = base_checkpoint(cfg)
    return {style: ensure(cfg, style, base) for style in styles}


@contextlib.contextmanager
def spawnable():
    """While open, the process's default start method is a standard one. A spawned child re-applies its
    parent's default start method before anything else, and inside a joblib worker (a sweep with
    `hydra/launcher=joblib`) that is 'loky', which the child cannot set up: every expert worker died
    at birth. The default is put back on exit."""
    previous = multiprocessing.get_start_method(allow_none=True)
    if previous in (None, *multiprocessing.get_all_start_methods()):
        yield
        return
    multiprocessing.set_start_method("spawn", force=True)
    try:
        yield
    finally:
        multiprocessing.set_start_method(previous, force=True)


def _ensure_in_worker(cfg, style: str) -> None:
    """One expert, built in a worker process from the job's (pickled, unresolved) config, at one thread."""
    register_configs()  # the config's resolvers, for its interpolations
    cfg = copy.deepcopy(cfg)
    with open_dict(cfg):
        cfg.threads = 1
    ensure(cfg, style)


# The statistic each style's shaping targets, and whether its expert should have the lowest or highest.
OWN_STATISTIC = {"smooth": ("action_change", operator.lt), "energy": ("energy", operator.lt),
                 "posture": ("abs_angle", operator.lt), "speed": ("x_vel", operator.gt)}


@torch.no_grad()
def style_statistics(policy_path, env_cfg, episodes: int, seed: int) -> dict:
    """Rollouts with sampled actions on the unshaped env: return and the statistic each style shapes
    (mean ‖a_t − a_{t−1}‖², mean ‖a_t‖², mean |torso angle|, mean torso height, mean forward velocity)."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from styleshot.algos.common import seed_everything

    seed_everything(seed)
    env = make_env(env_cfg, seed=seed, num_envs=1)
    actor = load_actor(policy_path, env.action_spec_unbatched, "sac")
    stats = {k: [] for k in ("return", "action_change", "energy", "abs_angle", "height", "x_vel")}
    with set_exploration_type(ExplorationType.RANDOM):
        for _ in range(episodes):
            td = env.rollout(max_episode_steps(env_cfg), actor, break_when_any_done=True)
            act, nxt = td["action"], td["next", "observation"]
            stats["return"].append(td["next", "reward"].sum().item())
            stats["action_change"].append((act[1:] - act[:-1]).pow(2).sum(-1).mean().item() if len(act) > 1 else 0.0)
            stats["energy"].append(act.pow(2).sum(-1).mean().item())
            stats["abs_angle"].append(nxt[:, ANGLE].abs().mean().item())
            stats["height"].append(nxt[:, Z].mean().item())
            stats["x_vel"].append(nxt[:, X_VEL].mean().item())
    env.close()
    return {k: sum(v) / len(v) for k, v in stats.items()}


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
            results[style] |= owns_its_style(results, style, cfg.env.styles)
            run.log_metrics({f"expert/{style}/{k}": v for k, v in results[style].items()}, step=0)
        run.log_metrics({f"expert/base/{k}": v for k, v in results["base"].items()}, step=0)
    keys = list(results["base"])
    print("policy   " + "".join(f"{k:>14}" for k in keys) + f"{'leads':>8}{'÷ base':>9}")
    for name, r in results.items():
        extra = f"{'yes' if r.get('leads') else 'no':>8}{r['return_ratio']:9.2f}" if name != "base" else ""
        print(f"{name:<9}" + "".join(f"{r[k]:14.3f}" for k in keys) + extra)
    return results


def owns_its_style(results: dict, style: str, styles) -> dict:
    """Whether `style`'s expert leads the other experts on its own statistic (posture: also a torso at
    least as high as theirs), and its return as a fraction of the base policy's."""
    key, better = OWN_STATISTIC[style]
    others = [results[s] for s in styles if s != style]
    leads = all(better(results[style][key], o[key]) for o in others)
    if style == "posture":
        leads = leads and all(results[style]["height"] >= o["height"] for o in others)
    return {"leads": float(leads), "return_ratio": results[style]["return"] / results["base"]["return"]}
