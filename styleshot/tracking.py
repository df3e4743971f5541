"""MLflow tracking without the fluent run stack.

- One experiment per env (`styleshot-hopper`); one run per Hydra job.
- A multirun sweep is a parent run created with `MlflowClient` in the launching process
  (`SweepCallback.on_multirun_start`); jobs find its id in the sweep folder and tag
  `mlflow.parentRunId`, so basic, joblib and submitit jobs nest the same way.
- Hydra skips `on_multirun_end` when a job fails, so `close_open_sweeps()` also runs from
  `styleshot.run`'s `finally` (and atexit): the parent always ends, FAILED if any child did.
- Stage outputs are found by a content key (a Merkle hash, tag `styleshot.content_key`) and
  prerequisites are built once, under a file lock, as top-level runs; their artifacts are
  downloaded once into `downloads/` beside the locks (`mlruns/downloads/` for the default store).
"""

from __future__ import annotations

import atexit
import contextlib
import fcntl
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Iterator, Optional

from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from styleshot import StyleshotError

KEY_TAG = "styleshot.content_key"
STAGE_TAG = "styleshot.stage"
SWEEP_TAG = "styleshot.sweep"
PARENT_TAG = "mlflow.parentRunId"
PARENT_FILE = "mlflow_parent_run_id"
_OPEN_SWEEPS: list[tuple[str, str]] = []  # (tracking uri, parent run id) created in this process
os.environ.setdefault("MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR", "false")  # one bar per download is noise


# ---------------------------------------------------------------- store

def _retry(fn: Callable, attempts: int = 12):
    """Call `fn`, retrying with backoff while sqlite reports a lock (parallel jobs on one file)."""
    for i in range(attempts):
        try:
            return fn()
        except Exception as exc:  # noqa: BLE001 - only lock errors are retried
            if "locked" not in str(exc).lower() or i == attempts - 1:
                raise
            time.sleep(min(0.05 * 2**i, 2.0))


def open_client(tcfg):
    """An MlflowClient for `tracking.uri`, checked to open, or one sentence saying why not."""
    from mlflow.tracking import MlflowClient

    uri = tcfg.uri
    if not uri:
        raise StyleshotError("tracking.uri is empty: give an MLflow URI or use tracking=none.")
    if uri.startswith("sqlite:///"):
        db = Path(uri[len("sqlite:///"):])
        try:
            db.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StyleshotError(f"tracking.uri '{uri}' cannot be opened: {exc.strerror} ({db.parent}).") from None
    saved = {k: os.environ.get(k) for k in ("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "MLFLOW_HTTP_REQUEST_TIMEOUT")}
    os.environ.setdefault("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "0")
    os.environ.setdefault("MLFLOW_HTTP_REQUEST_TIMEOUT", "5")
    try:
        client = MlflowClient(tracking_uri=uri)
        _retry(lambda: client.search_experiments(max_results=1))
    except Exception as exc:  # noqa: BLE001 - any failure to open is the same user error
        reason = str(exc).strip().splitlines()[0][:200] if str(exc).strip() else type(exc).__name__
        raise StyleshotError(f"tracking.uri '{uri}' cannot be opened: {reason}") from None
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return client


def experiment_id(client, tcfg, env_name: str) -> str:
    """The id of the env's experiment, created once (artifacts under `tracking.artifact_location`)."""
    name = f"{tcfg.experiment_prefix}-{env_name}"
    exp = _retry(lambda: client.get_experiment_by_name(name))
    if exp is not None:
        return exp.experiment_id
    location = None
    if tcfg.artifact_location:
        location = Path(tcfg.artifact_location, name).absolute().as_uri()
    try:
        return _retry(lambda: client.create_experiment(name, artifact_location=location))
    except Exception:  # noqa: BLE001 - another process created it first
        exp = _retry(lambda: client.get_experiment_by_name(name))
        if exp is None:
            raise
        return exp.experiment_id


# ---------------------------------------------------------------- runs

class NullRun:
    """Tracking switched off (`tracking=none`): every call is a no-op."""

    run_id: Optional[str] = None

    def log_metrics(self, metrics: dict, step: int) -> None: ...
    def log_params(self, params: dict) -> None: ...
    def set_tags(self, tags: dict) -> None: ...
    def log_artifact(self, path, artifact_path: str | None = None) -> None: ...
    def log_artifacts(self, path, artifact_path: str | None = None) -> None: ...
    def metric_history(self, key: str) -> list[tuple[int, float]]: return []


class Run:
    """One MLflow run, driven through the client (never the fluent stack)."""

    def __init__(self, client, run_id: str):
        self.client, self.run_id = client, run_id

    def log_metrics(self, metrics: dict, step: int) -> None:
        from mlflow.entities import Metric

        now = int(time.time() * 1000)
        items = [Metric(k, float(v), now, int(step)) for k, v in metrics.items()]
        for i in range(0, len(items), 200):
            _retry(lambda chunk=items[i:i + 200]: self.client.log_batch(self.run_id, metrics=chunk))

    def log_params(self, params: dict) -> None:
        from mlflow.entities import Param

        items = [Param(k[:250], str(v)[:6000]) for k, v in params.items()]
        for i in range(0, len(items), 100):
            _retry(lambda chunk=items[i:i + 100]: self.client.log_batch(self.run_id, params=chunk))

    def set_tags(self, tags: dict) -> None:
        from mlflow.entities import RunTag

        items = [RunTag(k, str(v)[:5000]) for k, v in tags.items()]
        _retry(lambda: self.client.log_batch(self.run_id, tags=items))

    def log_artifact(self, path, artifact_path: str | None = None) -> None:
        _retry(lambda: self.client.log_artifact(self.run_id, str(path), artifact_path))

    def log_artifacts(self, path, artifact_path: str | None = None) -> None:
        _retry(lambda: self.client.log_artifacts(self.run_id, str(path), artifact_path))

    def metric_history(self, key: str) -> list[tuple[int, float]]:
        """(step, value) of every logged value of `key`, by step."""
        return sorted((m.step, m.value) for m in _retry(lambda: self.client.get_metric_history(self.run_id, key)))

    def end(self, status: str) -> None:
        _retry(lambda: self.client.set_terminated(self.run_id, status))


def flatten(cfg: DictConfig | dict, prefix: str = "") -> dict:
    """Resolved config → {dotted.key: value} (lists kept as one value), for MLflow params."""
    container = OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else cfg
    out: dict = {}
    for key, value in container.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and value:
            out.update(flatten(value, f"{name}."))
        else:
            out[name] = value
    return out


def git_commit() -> str | None:
    """The commit of the styleshot code that runs (its checkout), if it is a git checkout."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent,
                             capture_output=True, text=True, timeout=5)
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def hydra_info() -> dict:
    """Overrides, choices, output folder and sweep folder of the current Hydra job, if any."""
    from hydra.core.hydra_config import HydraConfig

    if not HydraConfig.initialized():
        return {}
    hc = HydraConfig.get()
    choices = {k: v for k, v in hc.runtime.choices.items() if not k.startswith("hydra/") and v is not None}
    return {
        "overrides": list(hc.overrides.task),
        "choices": choices,
        "output_dir": hc.runtime.output_dir,
        "multirun": str(hc.mode) == "RunMode.MULTIRUN",
        "sweep_dir": hc.sweep.dir,
    }


def sweep_parent_id(info: dict) -> str | None:
    """The parent run id of this job's sweep, written by `SweepCallback` in the launching process."""
    if not info.get("multirun"):
        return None
    path = Path(info["sweep_dir"]) / PARENT_FILE
    if path.is_file():
        return path.read_text().strip() or None
    return os.environ.get("STYLESHOT_PARENT_RUN_ID")


def run_tags(cfg, stage: str, info: dict, content_key: str | None) -> dict:
    tags = {STAGE_TAG: stage, "styleshot.profile": cfg.profile.name, "styleshot.seed": cfg.seed}
    commit = git_commit()
    if commit:
        tags["mlflow.source.git.commit"] = commit
    if info:
        tags["hydra.overrides"] = " ".join(info["overrides"]) or "(none)"
        tags.update({f"choices.{k}": v for k, v in info["choices"].items()})
    if content_key:
        tags[KEY_TAG] = content_key
    return tags


@contextlib.contextmanager
def start_run(cfg, stage: str, content_key: str | None = None, nested_in_sweep: bool = True,
              resume_run_id: str | None = None, name: str | None = None) -> Iterator[Run | NullRun]:
    """A run for one job (or one prerequisite), ended in `finally`: FINISHED, or FAILED on error.

    Its wall time, less the prerequisites built inside it, is logged (`wall_time_s`) and printed
    when it ends.
    """
    if not cfg.tracking.enabled:
        with timed(stage):
            yield NullRun()
        return
    client = open_client(cfg.tracking)
    info = hydra_info() if nested_in_sweep else {}
    if resume_run_id:
        try:
            _retry(lambda: client.get_run(resume_run_id))
        except Exception:  # noqa: BLE001
            raise StyleshotError(f"The checkpoint's MLflow run {resume_run_id} is not in tracking.uri '{cfg.tracking.uri}'.") from None
        _retry(lambda: client.update_run(resume_run_id, status="RUNNING"))
        run = Run(client, resume_run_id)
    else:
        exp_id = experiment_id(client, cfg.tracking, cfg.env.name)
        tags = run_tags(cfg, stage, info, content_key)
        parent = sweep_parent_id(info) if nested_in_sweep else None
        if parent:
            tags[PARENT_TAG] = parent
        run_name = name or _run_name(stage, info, cfg)
        mlflow_run = _retry(lambda: client.create_run(exp_id, run_name=run_name, tags={k: str(v) for k, v in tags.items()}))
        run = Run(client, mlflow_run.info.run_id)
        run.log_params(flatten(cfg))
    status = "FAILED"
    try:
        with timed(stage, run) as own:
            yield run
        run.log_metrics({"wall_time_s": own()}, step=0)
        status = "FINISHED"
    finally:
        if info.get("output_dir") and (Path(info["output_dir"]) / ".hydra").is_dir():
            with contextlib.suppress(Exception):
                run.log_artifacts(Path(info["output_dir"]) / ".hydra", ".hydra")
        run.end(status)


_NESTED_SECONDS: list[float] = []  # per open run: seconds spent building prerequisites inside it


@contextlib.contextmanager
def timed(stage: str, run=None) -> Iterator[Callable[[], float]]:
    """Time a run's body; yields a getter of its own seconds (prerequisites built inside excluded)."""
    started, own = time.perf_counter(), [0.0]
    _NESTED_SECONDS.append(0.0)
    try:
        yield lambda: own[0]
    finally:
        wall = time.perf_counter() - started
        own[0] = wall - _NESTED_SECONDS.pop()
        if _NESTED_SECONDS:
            _NESTED_SECONDS[-1] += wall
    where = f" (run {run.run_id[:8]})" if run is not None else ""
    extra = f", {minutes(wall)} with the prerequisites it built" if wall - own[0] > 1 else ""
    say(f"{stage} finished in {minutes(own[0])}{extra}{where}")


def say(message: str) -> None:
    """One progress line on stderr (stage starts, reuses and wall times)."""
    print(f"[styleshot] {message}", file=sys.stderr, flush=True)


def minutes(seconds: float) -> str:
    return f"{int(seconds // 60)} min {seconds % 60:.0f} s"


def _run_name(stage: str, info: dict, cfg) -> str:
    extra = [o for o in info.get("overrides", []) if not o.startswith(("stage=", "profile=", "tracking"))]
    return f"{stage}-{cfg.env.name}-" + (",".join(extra)[:200] if extra else f"seed={cfg.seed}")


# ---------------------------------------------------------------- content keys

def content_key(stage: str, sub_config: Any, upstream: list[str], code_version: str, profile: str) -> str:
    """Merkle hash of a stage's own sub-config, its upstream keys, its code version and the profile."""
    if isinstance(sub_config, DictConfig):
        sub_config = OmegaConf.to_container(sub_config, resolve=True)
    payload = json.dumps({"stage": stage, "config": sub_config, "upstream": sorted(upstream),
                          "code": code_version, "profile": profile}, sort_keys=True, default=str)
    return hashlib.sha256(payload.encode()).hexdigest()[:20]


def find_finished(client, tcfg, env_name: str, key: str):
    """The newest FINISHED run tagged with `key`, or None."""
    exp_id = experiment_id(client, tcfg, env_name)
    runs = _retry(lambda: client.search_runs(
        [exp_id], filter_string=f"tags.`{KEY_TAG}` = '{key}' and attributes.status = 'FINISHED'",
        order_by=["attributes.start_time DESC"], max_results=1))
    return runs[0] if runs else None


def lock_dir(tcfg) -> Path:
    if tcfg.uri and tcfg.uri.startswith("sqlite:///"):
        return Path(tcfg.uri[len("sqlite:///"):]).parent / "locks"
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


def ensure(cfg, stage: str, key: str, artifact: str, build: Callable[[Run | NullRun, Path], Path]) -> Path:
    """A local copy of `artifact` from the finished run with `key`, building it first if missing.

    `build(run, out_dir)` trains the prerequisite and logs into `run`, `artifact` included.
    The prerequisite is a top-level run (never a sweep's child), so a 3-seed sweep shows 3 children.
    """
    if not cfg.tracking.enabled:
        return build(NullRun(), Path(tempfile.mkdtemp(prefix=f"styleshot-{stage}-")))
    client = open_client(cfg.tracking)
    with key_lock(cfg.tracking, key):
        found = find_finished(client, cfg.tracking, cfg.env.name, key)
        if found is not None:
            say(f"{stage} {key[:8]}: reused from run {found.info.run_id[:8]}")
        else:
            say(f"{stage} {key[:8]}: not in the store, building it")
            out_dir = Path(tempfile.mkdtemp(prefix=f"styleshot-{stage}-"))
            try:
                with start_run(cfg, stage, content_key=key, nested_in_sweep=False,
                               name=f"{stage}-{cfg.env.name}-{key[:8]}") as run:
                    build(run, out_dir)
            finally:
                shutil.rmtree(out_dir, ignore_errors=True)  # what matters was logged to the run
            found = _retry(lambda: client.get_run(run.run_id))
        return cached_artifact(client, cfg.tracking, found.info.run_id, artifact)


def cached_artifact(client, tcfg, run_id: str, artifact: str) -> Path:
    """A local copy of a finished run's `artifact`, downloaded once per store and machine into
    `downloads/<run id>/` beside the locks (a finished run's artifacts never change), so jobs and
    sweeps do not leave a copy of every checkpoint behind them."""
    target = lock_dir(tcfg).parent / "downloads" / run_id / artifact
    if not target.exists():
        target.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=".part-", dir=target.parent))
        try:
            os.replace(_retry(lambda: client.download_artifacts(run_id, artifact, str(staging))), target)
        finally:
            shutil.rmtree(staging, ignore_errors=True)
    return target


# ---------------------------------------------------------------- sweeps

class SweepCallback(Callback):
    """Creates a sweep's parent run before its jobs start and ends it when they are done."""

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        if not config.tracking.enabled:
            return
        client = open_client(config.tracking)
        exp_id = experiment_id(client, config.tracking, config.env.name)  # once, before parallel jobs
        overrides = list(config.hydra.overrides.task)
        tags = {SWEEP_TAG: "true", STAGE_TAG: config.stage, "hydra.overrides": " ".join(overrides) or "(none)",
                "hydra.sweep.dir": str(config.hydra.sweep.dir)}
        commit = git_commit()
        if commit:
            tags["mlflow.source.git.commit"] = commit
        run = _retry(lambda: client.create_run(exp_id, run_name=f"sweep-{config.stage}-{time.strftime('%Y%m%d-%H%M%S')}", tags=tags))
        run_id = run.info.run_id
        sweep_dir = Path(config.hydra.sweep.dir)
        sweep_dir.mkdir(parents=True, exist_ok=True)
        (sweep_dir / PARENT_FILE).write_text(run_id)
        os.environ["STYLESHOT_PARENT_RUN_ID"] = run_id
        _OPEN_SWEEPS.append((config.tracking.uri, run_id))

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        close_open_sweeps()


def close_open_sweeps(failed: bool = False) -> None:
    """End every parent run this process opened: FAILED if a job failed or a child never finished."""
    if not _OPEN_SWEEPS:
        return
    from mlflow.tracking import MlflowClient

    while _OPEN_SWEEPS:
        uri, run_id = _OPEN_SWEEPS.pop()
        with contextlib.suppress(Exception):
            client = MlflowClient(tracking_uri=uri)
            parent = _retry(lambda: client.get_run(run_id))
            if parent.info.status != "RUNNING":
                continue
            children = _retry(lambda: client.search_runs(
                [parent.info.experiment_id], filter_string=f"tags.`{PARENT_TAG}` = '{run_id}'"))
            ok = not failed and bool(children) and all(c.info.status == "FINISHED" for c in children)
            _retry(lambda: client.set_terminated(run_id, "FINISHED" if ok else "FAILED"))


atexit.register(close_open_sweeps)
