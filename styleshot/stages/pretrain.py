"""Stage `pretrain`: the base policy π0 (paper §3), SAC or PPO on the task reward alone.

A build trains at one torch thread whatever `threads` says, so the weights under a content key do not
depend on the machine's thread count. With `algo.candidates=K` (SAC), K candidates with their own
seeds are built as their own runs, `profile.candidate_jobs` side by side, and the base is the one
with the best mode return on fresh episodes (`choose`), reported on other fresh episodes.
"""

from __future__ import annotations

import contextlib
import copy
import shutil
import tempfile
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf, open_dict

from styleshot import StyleshotError
from styleshot.algos.checkpoint import atomic_torch_save, load_checkpoint, load_train_state
from styleshot.algos.common import eval_episodes, evaluate_policy, seed_everything
from styleshot.algos.registry import load_actor, trainer
from styleshot.config import register_configs
from styleshot.console import say
from styleshot.envs import make_env, make_eval_env, max_episode_steps
from styleshot.envs.hopper import CONSTRAINT_KEYS, JUDGING_KEYS, REGIME_KEYS
from styleshot.store import cache, tracking, workers

CANDIDATE_SEED_STRIDE = 1000  # candidate i of seed s trains with seed s + 1000 i (candidate 0: the one-candidate build)
CHOOSE_SEED, REPORT_SEED = 20_000, 30_000  # env seed offsets of the episodes that choose and of those that report


def candidates(cfg) -> int:
    """The base's candidates (`algo.candidates`, SAC); 1 for PPO."""
    return int(cfg.algo.get("candidates", 1) or 1)


def content_key(cfg, seed: int) -> str:
    """Key of a base policy: env (its expert shapings aside), algo (budgets and candidates included),
    seed, code version and profile; with K candidates, their keys are its upstream."""
    env = OmegaConf.to_container(cfg.env, resolve=True)
    env.pop("shaping", None)  # only the experts use it
    for key in (*JUDGING_KEYS, *REGIME_KEYS, *CONSTRAINT_KEYS):  # how rollouts are judged, style rollouts act, experts train
        env.pop(key, None)
    sub = {"env": env,
           "algo": OmegaConf.to_container(cfg.algo, resolve=True), "seed": seed}
    upstream = []
    if candidates(cfg) > 1:
        sub["choose_episodes"] = cfg.profile.eval_episodes
        upstream = [content_key(candidate_cfg(cfg, seed, i), candidate_seed(seed, i)) for i in range(candidates(cfg))]
    return cache.content_key("pretrain", sub, upstream, cfg.env.name, cfg.profile.name)


def candidate_seed(seed: int, index: int) -> int:
    return seed + CANDIDATE_SEED_STRIDE * index


def candidate_cfg(cfg, seed: int, index: int):
    """The config of candidate `index` of the base with `seed`: one candidate, its own seed, nothing to resume."""
    out = copy.deepcopy(cfg)
    with open_dict(out):
        out.algo.candidates = 1
        out.seed = candidate_seed(seed, index)
        out.resume = None
    return out


@contextlib.contextmanager
def one_thread():
    """Torch at one intra-op thread while open (a build's weights then depend on its key alone)."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def train(cfg, run, out_dir: Path, resume_state: dict | None = None, init_state: dict | None = None,
          shaping: str | None = None, style=None, style_reward=None) -> dict:
    """Seed, build the envs, run the chosen algorithm's loop, log the checkpoint and policy.

    `shaping=STYLE` trains on that style's shaped reward (the experts) and evaluates on it too;
    `style` (what the loop mixes its reward with) and `style_reward` (its env transform) train a
    constrained expert (`stages.experts.ConstrainedExpert`). It trains at one thread (`one_thread`),
    whatever `threads` says.
    """
    seed_everything(cfg.seed)
    env = make_env(cfg.env, seed=cfg.seed, shaping=shaping, style_reward=style_reward)
    eval_env = make_eval_env(cfg.env, seed=cfg.seed + 10_000, episodes=eval_episodes(cfg), shaping=shaping)
    try:
        with one_thread():
            result = trainer(cfg.algo.name)(cfg, env, eval_env, run, out_dir, resume_state, init_state, style=style)
    finally:
        env.close()
        eval_env.close()
    run.log_artifact(result["checkpoint"])
    run.log_artifact(result["policy"])
    return result


def output_dir() -> Path:
    """The Hydra job's output folder; called without Hydra (in-process), a fresh one under ./outputs."""
    info = tracking.hydra_info()
    if info:
        return Path(info["output_dir"])
    (Path.cwd() / "outputs").mkdir(exist_ok=True)
    return Path(tempfile.mkdtemp(prefix="job-", dir=Path.cwd() / "outputs"))


def run(cfg) -> dict:
    """The `stage=pretrain` job: train with the job's `seed`; `resume=PATH` continues a checkpoint.
    With `algo.candidates=K` > 1: the best of K candidates (`train_best`); each resumes itself."""
    if candidates(cfg) > 1:
        if cfg.resume:
            raise StyleshotError(f"resume= continues one training state, but algo.candidates={candidates(cfg)} "
                                 "builds several: drop resume= (a killed candidate resumes from its own run).")
        key = content_key(cfg, cfg.seed)
        with cache.key_lock(cfg.tracking, key) if cfg.tracking.enabled else contextlib.nullcontext():
            with tracking.start_run(cfg, "pretrain", content_key=key) as run:
                result = train_best(cfg, run, output_dir())
        print(f"pretrain: best of {candidates(cfg)} candidates, #{result['chosen']}, eval/return "
              f"{result['metrics']['eval/return']:.1f}, policy at {result['policy']}")
        return result
    resume_state = load_train_state(cfg.resume, cfg.algo.name, styled=False) if cfg.resume else None
    run_id = resume_state.get("run_id") if resume_state else None
    key = content_key(cfg, cfg.seed)
    with cache.key_lock(cfg.tracking, key) if cfg.tracking.enabled else contextlib.nullcontext():
        if resume_state is None and cfg.tracking.enabled:  # the same command after a kill: resume that run
            client = tracking.open_client(cfg.tracking)
            previous = cache.resumable_run(client, cfg.tracking, cfg.env.name, key)
            resume_state = cache.resume_state(client, cfg.tracking, previous) if previous is not None else None
            if resume_state is not None:  # None: no killed run, or its state unreadable (said): built afresh
                run_id = previous.info.run_id
                say(f"pretrain {key[:8]}: resuming run {run_id[:8]} from its checkpoint at {resume_state['frames']} frames")
        with tracking.start_run(cfg, "pretrain", content_key=key, resume_run_id=run_id, resumable=True) as run:
            result = train(cfg, run, output_dir(), resume_state)
    print(f"pretrain: {result['frames']} frames, eval/return {result['metrics']['eval/return']:.1f}, "
          f"policy at {result['policy']}")
    return result


def ensure_candidates(cfg) -> list[Path]:
    """Each candidate's checkpoint.pt (its kept weights and buffer): reused by content key, or built,
    `profile.candidate_jobs` at a time in worker processes (each at one thread, so the weights are
    those a one-at-a-time build gives)."""
    configs = [candidate_cfg(cfg, cfg.seed, i) for i in range(candidates(cfg))]
    keys = [content_key(c, c.seed) for c in configs]
    unbuilt = set(cache.missing_keys(cfg, keys)) if cfg.tracking.enabled else set()
    missing = [c for c, key in zip(configs, keys) if key in unbuilt]
    jobs = min(int(cfg.profile.candidate_jobs), len(missing))
    if jobs > 1:  # without a store a worker's build could not be found again: then one at a time, here
        workers.map_in_processes(_ensure_candidate_in_worker, [(c,) for c in missing], jobs)
    return [ensure_one(c, "checkpoint.pt") for c in configs]


def _ensure_candidate_in_worker(cfg) -> None:
    register_configs()  # the config's resolvers, for its interpolations
    ensure_one(cfg, "checkpoint.pt")


def choose(cfg, checkpoints: list[Path]) -> tuple[int, dict]:
    """The candidate with the best mean mode return on `profile.eval_episodes` fresh episodes, the
    same ones for each (env seed `seed` + CHOOSE_SEED), and every candidate's score."""
    scores = []
    for path in checkpoints:
        env = make_eval_env(cfg.env, seed=cfg.seed + CHOOSE_SEED, episodes=cfg.profile.eval_episodes)
        try:
            actor = load_actor(path, env.action_spec_unbatched, cfg.algo.name)
            scores.append(evaluate_policy(actor, env, cfg.profile.eval_episodes, max_episode_steps(cfg.env), "choose")["choose/return"])
        finally:
            env.close()
    metrics = {f"candidates/{i}/choose_return": score for i, score in enumerate(scores)}
    return int(np.argmax(scores)), metrics


def train_best(cfg, run, out_dir: Path) -> dict:
    """The base as the best of `algo.candidates` candidates (`choose`), its checkpoint and policy
    logged in `run`, its mode and sampled returns reported on other fresh episodes (`eval/...`)."""
    checkpoints = ensure_candidates(cfg)
    with one_thread():  # the choice, like the builds, the same at any `threads`
        chosen, metrics = choose(cfg, checkpoints)
    out_dir.mkdir(parents=True, exist_ok=True)
    checkpoint = Path(shutil.copyfile(checkpoints[chosen], out_dir / "checkpoint.pt"))
    policy = atomic_torch_save(load_checkpoint(checkpoint, cfg.algo.name)["policy"], out_dir / "policy.pt")
    env = make_eval_env(cfg.env, seed=cfg.seed + REPORT_SEED, episodes=cfg.profile.eval_episodes)
    try:
        actor = load_actor(policy, env.action_spec_unbatched, cfg.algo.name)
        steps, episodes = max_episode_steps(cfg.env), cfg.profile.eval_episodes
        with one_thread():
            metrics |= evaluate_policy(actor, env, episodes, steps, "eval")
            metrics |= evaluate_policy(actor, env, episodes, steps, "eval/sampled", deterministic=False)
    finally:
        env.close()
    metrics |= {"pretrain/candidates": len(checkpoints), "pretrain/chosen": chosen,
                "pretrain/chosen_seed": candidate_seed(cfg.seed, chosen)}
    run.log_metrics(metrics, step=int(cfg.algo.total_frames))
    run.log_artifact(checkpoint)
    run.log_artifact(policy)
    return {"actor": actor, "frames": int(cfg.algo.total_frames), "metrics": metrics, "chosen": chosen,
            "checkpoint": checkpoint, "policy": policy}


def prerequisite_cfg(cfg):
    """`cfg` as a prerequisite builds it: with `pipeline.seed` and nothing to resume."""
    pre = copy.deepcopy(cfg)
    with open_dict(pre):
        pre.seed = cfg.pipeline.seed
        pre.resume = None
    return pre


def ensure(cfg, artifact: str = "policy.pt") -> Path:
    """The base policy's `artifact` (policy.pt or checkpoint.pt) with `pipeline.seed`: reused by
    content key, built if missing (the best of `algo.candidates`, each a build of its own)."""
    return ensure_one(prerequisite_cfg(cfg), artifact)


def ensure_one(pre, artifact: str) -> Path:
    """`artifact` of the base `pre` (a prerequisite config) builds: one candidate's training (resumable),
    or with `algo.candidates` > 1 the choice among them."""
    stem = artifact.removesuffix(".pt")
    if candidates(pre) > 1:
        return cache.ensure(pre, "pretrain", content_key(pre, pre.seed), artifact,
                            lambda run, out_dir: train_best(pre, run, out_dir)[stem])
    return cache.ensure(pre, "pretrain", content_key(pre, pre.seed), artifact,
                        lambda run, out_dir, state: train(pre, run, out_dir, state)[stem], resumable=True)
