"""The build cache: stage outputs found by content key, prerequisites built once (under a lock).

A content key is a Merkle hash of a stage's own sub-config, its upstream keys, the profile and
its code: the fingerprint of the source of the stage's module and of every styleshot module it
imports (transitively), parsed so that comments and docstrings do not count. Any change to the
code a stage runs therefore changes its key, with no version number to forget to bump; modules
that cannot change an output (tracking, console, plots, reports) and the other env's modules are
left out, so a refactor of the store or an Overcooked change does not rebuild a Hopper base.
"""

from __future__ import annotations

import ast
import contextlib
import fcntl
import functools
import hashlib
import json
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

from omegaconf import DictConfig, OmegaConf

from styleshot import StyleshotError
from styleshot.console import say
from styleshot.store.tracking import (KEY_TAG, LEASE_HOST_TAG, LEASE_PID_TAG, RESUME_DIR, RESUME_TAG, UNREADABLE_TAG,
                                      LostLease, NullRun, Run, TrackingUnreachable, close_dead_runs, experiment_id,
                                      holds_lease, lease_alive, open_client, package_version, retry, sqlite_path,
                                      start_run)

PACKAGE_DIR = Path(__file__).resolve().parents[1]  # the styleshot package
# Modules whose code cannot change a stage's output.
OUTPUT_NEUTRAL = ("styleshot.store.tracking", "styleshot.store.cache", "styleshot.console", "styleshot.media.plots",
                  "styleshot.discriminator.plots", "styleshot.report", "styleshot.config", "styleshot.run",
                  "styleshot.interrupts", "styleshot.media.frames", "styleshot.store.workers")  # media: the frames a run draws, never what it trains
OTHER_ENV_MODULES = {"hopper": ("styleshot.envs.overcooked", "styleshot.envs.agents"),
                     "overcooked": ("styleshot.envs.hopper",)}


def module_file(name: str, root: Path = PACKAGE_DIR) -> Path | None:
    """The source file of styleshot module `name` under `root` (a package's __init__.py), or None."""
    parts = name.split(".")[1:]
    path = root.joinpath(*parts)
    if path.with_suffix(".py").is_file():
        return path.with_suffix(".py")
    return path / "__init__.py" if (path / "__init__.py").is_file() else None


def imported_modules(tree: ast.AST, root: Path = PACKAGE_DIR) -> set[str]:
    """The styleshot modules a parsed module imports anywhere (lazy imports inside functions too)."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.split(".")[0] == "styleshot"}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").split(".")[0] == "styleshot":
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names if module_file(f"{node.module}.{a.name}", root)}
    return out


def without_docstrings(tree: ast.AST) -> ast.AST:
    """`tree` with every module, class and function docstring removed (comments never parse)."""
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
                    and isinstance(body[0].value.value, str):
                node.body = body[1:] or [ast.Pass()]
    return tree


@functools.cache
def code_fingerprint(module: str, env_name: str, root: Path = PACKAGE_DIR) -> str:
    """Hash of the code that `module` runs for `env_name`: its source and its styleshot imports'
    (the package at `root`)."""
    skip = set(OUTPUT_NEUTRAL) | set(OTHER_ENV_MODULES.get(env_name, ()))
    trees, todo, digest = {}, [module], hashlib.sha256()
    while todo:
        name = todo.pop()
        path = module_file(name, root)
        if name in trees or name in skip or path is None:
            continue
        trees[name] = ast.parse(path.read_text())
        todo += sorted(imported_modules(trees[name], root))
    for name in sorted(trees):
        digest.update(f"{name}\n{ast.dump(without_docstrings(trees[name]))}\n".encode())
    return digest.hexdigest()[:16]


# The libraries whose version can change a stage's output (numerics, envs, estimators), per env; in every key.
OUTPUT_LIBRARIES = ("torch", "torchrl", "tensordict", "numpy", "scikit-learn")
ENV_LIBRARIES = {"hopper": ("gymnasium", "mujoco"), "overcooked": ("overcooked", "pettingzoo"), "point": ()}


@functools.cache
def library_versions(env_name: str) -> dict:
    """{package: version} of the libraries that can change an output on `env_name`."""
    return {name: package_version(name) for name in (*OUTPUT_LIBRARIES, *ENV_LIBRARIES.get(env_name, ()))}


def content_key(stage: str, sub_config: Any, upstream: list[str], env_name: str, profile: str) -> str:
    """Merkle hash of a stage's own sub-config, its upstream keys, its code, the profile and the
    versions of the libraries that compute it (`library_versions`)."""
    if isinstance(sub_config, DictConfig):
        sub_config = OmegaConf.to_container(sub_config, resolve=True, enum_to_str=True)
    code = code_fingerprint(f"styleshot.stages.{stage}", env_name)
    payload = json.dumps({"stage": stage, "config": sub_config, "upstream": sorted(upstream),
                          "code": code, "profile": profile, "libraries": library_versions(env_name)},
                         sort_keys=True, default=str)
    return hashlib.sha256(payload.encode()).hexdigest()[:20]


def find_finished(client, tcfg, env_name: str, key: str):
    """The newest FINISHED run tagged with `key`, or None."""
    exp_id = experiment_id(client, tcfg, env_name)
    runs = retry(lambda: client.search_runs(
        [exp_id], filter_string=f"tags.`{KEY_TAG}` = '{key}' and attributes.status = 'FINISHED'",
        order_by=["attributes.start_time DESC"], max_results=1))
    return runs[0] if runs else None


def missing_keys(cfg, keys: list[str]) -> list[str]:
    """The `keys` the store holds no finished run of (all of them without tracking); one client."""
    if not cfg.tracking.enabled:
        return list(keys)
    client = open_client(cfg.tracking)
    return [key for key in keys if find_finished(client, cfg.tracking, cfg.env.name, key) is None]


def lock_dir(tcfg) -> Path:
    """Where the per-key build locks live: tracking.lock_dir, else beside an sqlite store, else in the
    user's cache folder (per machine)."""
    if tcfg.get("lock_dir"):
        return Path(tcfg.lock_dir)
    if (db := sqlite_path(tcfg.uri)) is not None:
        return db.parent / "locks"
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "styleshot" / "locks"


@contextlib.contextmanager
def key_lock(tcfg, key: str):
    """An exclusive file lock per content key: parallel jobs needing one prerequisite build it once."""
    path = lock_dir(tcfg)
    path.mkdir(parents=True, exist_ok=True)
    with open(path / f"{key}.lock", "w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def unfinished_runs(client, tcfg, env_name: str, key: str) -> list:
    """Runs tagged with `key` that did not finish (RUNNING, KILLED, FAILED), newest first."""
    exp_id = experiment_id(client, tcfg, env_name)
    return retry(lambda: client.search_runs(
        [exp_id], filter_string=f"tags.`{KEY_TAG}` = '{key}' and attributes.status != 'FINISHED'",
        order_by=["attributes.start_time DESC"]))


def resumable_run(client, tcfg, env_name: str, key: str):
    """The newest unfinished run with `key` whose builder is gone and that completed a training state
    (its `styleshot.resume.slot` tag), or None. A RUNNING run whose lease is dead (no heartbeat for
    tracking.lease_timeout_s, or its process gone from this host) is closed as KILLED first; one whose
    builder may be alive is left alone, so it is not resumed twice. A run whose state could not be read is
    never picked again."""
    for run in unfinished_runs(client, tcfg, env_name, key):
        if run.info.status == "RUNNING" and not close_dead_runs(client, [run], tcfg.lease_timeout_s):
            continue
        if RESUME_TAG in run.data.tags and UNREADABLE_TAG not in run.data.tags:
            return run
    return None


def live_builder(client, tcfg, env_name: str, key: str, other_than: str | None = None):
    """The oldest RUNNING run with `key` whose builder may be alive (its lease), other than `other_than`."""
    live = [r for r in unfinished_runs(client, tcfg, env_name, key)
            if r.info.status == "RUNNING" and r.info.run_id != other_than and lease_alive(r.data.tags, tcfg.lease_timeout_s)]
    return min(live, key=lambda r: (r.info.start_time, r.info.run_id), default=None)


def claim(client, tcfg, env_name: str, key: str, run, resumed: bool) -> None:
    """Raise `LostLease` unless `run` holds the build of `key`: no run has finished it, no older live
    run builds it, and (a resumed run) its lease still names this process a moment after this process
    wrote it. Creating a run is atomic, so of two builders that missed each other's file lock the one
    created first goes on, and the other sees it; two resuming one run at once: the last to write its
    lease goes on. A rival that finished between this builder's look for a finished run and its look
    for a live one is seen here, after this run exists, so it is reused rather than built twice."""
    if resumed:
        time.sleep(min(2.0, tcfg.lease_poll_s))
    done = find_finished(client, tcfg, env_name, key)
    if done is not None:
        raise LostLease(done.info.run_id)
    own = retry(lambda: client.get_run(run.run_id))
    rival = live_builder(client, tcfg, env_name, key, other_than=run.run_id)
    if rival is not None and (rival.info.start_time, rival.info.run_id) < (own.info.start_time, own.info.run_id):
        raise LostLease(rival.info.run_id)
    if not holds_lease(own.data.tags):
        raise LostLease(run.run_id)


def resume_state(client, tcfg, run) -> dict | None:
    """The training state a resumable run last completed (downloaded to a temporary folder), or None, in
    one sentence naming the run, when it cannot be read: the run is then tagged so that no later job
    tries it again, and the key is built afresh."""
    from styleshot.algos.checkpoint import load_checkpoint

    artifact = f"{RESUME_DIR}/{run.data.tags[RESUME_TAG]}/checkpoint.pt"
    try:
        with tempfile.TemporaryDirectory() as tmp:
            return load_checkpoint(retry(lambda: client.download_artifacts(run.info.run_id, artifact, tmp)))
    except TrackingUnreachable:
        raise
    except Exception as exc:  # noqa: BLE001 - a missing or damaged file is the same fault
        reason = str(exc).strip().splitlines()[0][:160] if str(exc).strip() else type(exc).__name__
        say(f"run {run.info.run_id[:8]}'s checkpoint {artifact} cannot be read ({reason}): building it afresh")
        retry(lambda: client.set_tag(run.info.run_id, UNREADABLE_TAG, reason))
        return None


def ensure(cfg, stage: str, key: str, artifact: str, build: Callable[..., Path],
           describe: dict | None = None, resumable: bool = False) -> Path:
    """A local copy of `artifact` from the finished run with `key`, building it first if missing.

    `build(run, out_dir)` trains the prerequisite and logs into `run`, `artifact` included.
    The prerequisite is a top-level run (never a sweep's child), so a 3-seed sweep shows 3 children;
    `describe` ({param: value}: an expert's style, a discriminator's family) names what it is, in
    its params, its tags and its run name. `resumable` (a base policy, an expert): the build
    checkpoints into its run under a lease, and a build that was killed is resumed in its own run
    from its last checkpoint, `build(run, out_dir, resume_state)`.
    """
    describe = describe or {}
    if not cfg.tracking.enabled:  # tracking=none: built in this process, every time, and kept nowhere
        out_dir = Path(tempfile.mkdtemp(prefix=f"styleshot-{stage}-"))
        return build(NullRun(), out_dir, None) if resumable else build(NullRun(), out_dir)
    client = open_client(cfg.tracking)
    with key_lock(cfg.tracking, key):
        found = build_once(cfg, client, stage, key, build, describe, resumable)
        return cached_artifact(client, cfg.tracking, found.info.run_id, artifact)


def build_once(cfg, client, stage: str, key: str, build: Callable[..., Path], describe: dict, resumable: bool):
    """The finished run with `key`: found, or built here (resumed, if a killed build left a checkpoint).
    Every build is leased: while another process's build of `key` is alive (a machine that does not
    share this one's file lock), this one waits for it rather than building it twice."""
    tcfg, waiting, since = cfg.tracking, None, time.monotonic()
    while True:
        found = find_finished(client, tcfg, cfg.env.name, key)
        if found is not None:
            say(f"{stage} {key[:8]}: reused from run {found.info.run_id[:8]}")
            return found
        rival = live_builder(client, tcfg, cfg.env.name, key)
        if rival is not None:
            who = (f"run {rival.info.run_id[:8]} on {rival.data.tags.get(LEASE_HOST_TAG, '?')} "
                   f"(pid {rival.data.tags.get(LEASE_PID_TAG, '?')})")
            if waiting != rival.info.run_id:
                say(f"{stage} {key[:8]}: being built by {who}: waiting for it")
                waiting = rival.info.run_id
            if time.monotonic() - since > tcfg.build_wait_s:
                raise StyleshotError(f"{stage} {key[:8]}: {who} has been building it for longer than tracking.build_wait_s "
                                     f"({tcfg.build_wait_s:.0f} s): stop that process, or wait longer with a larger "
                                     "tracking.build_wait_s.")
            time.sleep(min(tcfg.lease_poll_s, tcfg.build_wait_s))
            continue
        previous = resumable_run(client, tcfg, cfg.env.name, key)  # also closes a dead builder's run as KILLED
        previous = previous if resumable else None
        state = resume_state(client, tcfg, previous) if previous is not None else None
        if state is not None:
            say(f"{stage} {key[:8]}: resuming run {previous.info.run_id[:8]} from its checkpoint at {state['frames']} frames")
        elif previous is None:
            say(f"{stage} {key[:8]}: not in the store, building it")
        out_dir = Path(tempfile.mkdtemp(prefix=f"styleshot-{stage}-"))
        run = None
        try:
            name = "-".join([stage, cfg.env.name, *map(str, describe.values()), key[:8]])
            with start_run(cfg, stage, content_key=key, name=name, prerequisite=describe, resumable=resumable,
                           resume_run_id=previous.info.run_id if state is not None else None) as run:
                claim(client, tcfg, cfg.env.name, key, run, resumed=state is not None)
                if resumable:
                    build(run, out_dir, state)
                else:
                    build(run, out_dir)
            return retry(lambda: client.get_run(run.run_id))
        except LostLease as lost:
            say(f"{stage} {key[:8]}: run {lost.args[0][:8]} claimed it first")
            if state is None and run is not None:
                retry(lambda: client.set_terminated(run.run_id, "KILLED"))  # an empty claim that lost
                retry(lambda: client.delete_run(run.run_id))
        finally:
            shutil.rmtree(out_dir, ignore_errors=True)  # what matters was logged to the run


def cached_artifact(client, tcfg, run_id: str, artifact: str) -> Path:
    """A local copy of a finished run's `artifact`, downloaded once per store and machine into
    `downloads/<run id>/` beside the locks (a finished run's artifacts never change), so jobs and
    sweeps do not leave a copy of every checkpoint behind them."""
    target = lock_dir(tcfg).parent / "downloads" / run_id / artifact
    if not target.exists():
        target.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=".part-", dir=target.parent))
        try:
            os.replace(retry(lambda: client.download_artifacts(run_id, artifact, str(staging))), target)
        finally:
            shutil.rmtree(staging, ignore_errors=True)
    return target


