"""Stage `pretrain`: the base policy π0 (paper §3), SAC or PPO on the task reward alone."""

from __future__ import annotations

import contextlib
import copy
import tempfile
from pathlib import Path

import torch
from omegaconf import OmegaConf, open_dict

from styleshot import StyleshotError
from styleshot.algos.checkpoint import load_checkpoint
from styleshot.algos.common import seed_everything
from styleshot.algos.registry import trainer
from styleshot.console import say
from styleshot.envs import make_env
from styleshot.store import cache, tracking



def content_key(cfg, seed: int) -> str:
    """Key of a base policy: env (its expert shapings aside), algo (budgets included), seed, code
    version and profile."""
    env = OmegaConf.to_container(cfg.env, resolve=True)
    env.pop("shaping", None)  # only the experts use it
    sub = {"env": env,
           "algo": OmegaConf.to_container(cfg.algo, resolve=True), "seed": seed}
    return cache.content_key("pretrain", sub, [], cfg.env.name, cfg.profile.name)


def train(cfg, run, out_dir: Path, resume_state: dict | None = None, init_state: dict | None = None,
          shaping: str | None = None) -> dict:
    """Seed, build the envs, run the chosen algorithm's loop, log the checkpoint and policy.

    `shaping=STYLE` trains on that style's shaped reward (the experts) and evaluates on it too.
    """
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    seed_everything(cfg.seed)
    env = make_env(cfg.env, seed=cfg.seed, shaping=shaping)
    eval_env = make_env(cfg.env, seed=cfg.seed + 10_000, num_envs=1, shaping=shaping)
    try:
        result = trainer(cfg.algo.name)(cfg, env, eval_env, run, out_dir, resume_state, init_state)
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
    """The `stage=pretrain` job: train with the job's `seed`; `resume=PATH` continues a checkpoint."""
    resume_state = load_checkpoint(cfg.resume, cfg.algo.name) if cfg.resume else None
    if resume_state is not None and resume_state.get("kind") != "train_state":
        raise StyleshotError(f"Checkpoint '{cfg.resume}' holds a policy, not a training state: resume from checkpoint.pt.")
    run_id = resume_state.get("run_id") if resume_state else None
    key = content_key(cfg, cfg.seed)
    with cache.key_lock(cfg.tracking, key) if cfg.tracking.enabled else contextlib.nullcontext():
        if resume_state is None and cfg.tracking.enabled:  # the same command after a kill: resume that run
            client = tracking.open_client(cfg.tracking)
            previous = cache.resumable_run(client, cfg.tracking, cfg.env.name, key)
            if previous is not None:
                resume_state = cache.resume_state(client, cfg.tracking, previous)
                run_id = previous.info.run_id
                say(f"pretrain {key[:8]}: resuming run {run_id[:8]} from its checkpoint at {resume_state['frames']} frames")
        with tracking.start_run(cfg, "pretrain", content_key=key, resume_run_id=run_id, resumable=True) as run:
            result = train(cfg, run, output_dir(), resume_state)
    print(f"pretrain: {result['frames']} frames, eval/return {result['metrics']['eval/return']:.1f}, "
          f"policy at {result['policy']}")
    return result


def prerequisite_cfg(cfg):
    """`cfg` as a prerequisite builds it: with `pipeline.seed` and nothing to resume."""
    pre = copy.deepcopy(cfg)
    with open_dict(pre):
        pre.seed = cfg.pipeline.seed
        pre.resume = None
    return pre


def ensure(cfg, artifact: str = "policy.pt") -> Path:
    """The base policy's `artifact` (policy.pt or checkpoint.pt) with `pipeline.seed`: reused by
    content key, built if missing."""
    pre = prerequisite_cfg(cfg)
    return cache.ensure(pre, "pretrain", content_key(pre, pre.seed), artifact,
                        lambda run, out_dir, state: train(pre, run, out_dir, state)[artifact.removesuffix(".pt")],
                        resumable=True)
