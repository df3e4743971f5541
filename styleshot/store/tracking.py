"""MLflow runs without the fluent run stack: one run per job, a sweep as a parent run with children.

- One experiment per env (`styleshot-hopper`); one run per Hydra job.
- A multirun sweep is a parent run created with `MlflowClient` in the launching process
  (`SweepCallback.on_multirun_start`); jobs find its id in the sweep folder and tag
  `mlflow.parentRunId`, so basic, joblib and submitit jobs nest the same way.
- Hydra skips `on_multirun_end` when a job fails, so `close_open_sweeps()` also runs from
  `styleshot.run`'s `finally` (and atexit): the parent always ends, FAILED if any child did.
- Prerequisites are found and built by `styleshot.store.cache`; they log here as top-level runs.
- A run interrupted by Ctrl-C or SIGTERM (`kill`, a cluster scheduler; `styleshot.interrupts` turns
  it into an exception, so every `finally` runs) ends KILLED, not FAILED or RUNNING.
- Every run, a sweep's parent included, carries a lease (host, pid, a heartbeat beaten while it runs). A run
  that a SIGKILL, a crash or a killed sweep worker left RUNNING is closed KILLED by the next run started in
  its experiment (`close_dead_runs`), and a sweep interrupted in this process closes its dead children.
"""

from __future__ import annotations

import atexit
import contextlib
import functools
import hashlib
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable, Iterator, Optional

from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from styleshot import StyleshotError
from styleshot.console import timed

KEY_TAG = "styleshot.content_key"
STAGE_TAG = "styleshot.stage"
SWEEP_TAG = "styleshot.sweep"
PARENT_TAG = "mlflow.parentRunId"
# A run's lease: which process runs it, and when it last showed it was alive (unix seconds).
LEASE_HOST_TAG = "styleshot.lease.host"
LEASE_PID_TAG = "styleshot.lease.pid"
HEARTBEAT_TAG = "styleshot.lease.heartbeat"
RESUME_DIR = "resume"  # a resumable run's periodic training state: resume/<slot>/checkpoint.pt
RESUME_SLOTS = ("a", "b")  # written in turn, so a kill mid-upload never touches the last complete one
RESUME_TAG = "styleshot.resume.slot"  # the slot of the last complete checkpoint (set with its metrics)
RESUMED_FROM_SWEEP_TAG = "styleshot.resumed_from_sweep"  # the sweep a resumed job was first started by
UNREADABLE_TAG = "styleshot.resume.unreadable"  # its checkpoint could not be read: never resumed again
PARENT_FILE = "mlflow_parent_run_id"
POLICY_FILE = "policy.pt"  # a run's trained policy: logged as its MLflow Model too
MODEL_TAG = "styleshot.model_uri"  # that model's models:/ URI (mlflow.pyfunc.load_model)
# (tracking uri, parent run id, lease timeout, the parent's heartbeat) of the sweeps opened in this process
_OPEN_SWEEPS: list[tuple[str, str, float, contextlib.ExitStack]] = []
CHILD_EXIT_WAIT_S = 10.0  # an interrupted sweep waits this long for its killed workers' processes to be gone
os.environ.setdefault("MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR", "false")  # one bar per download is noise


def warn(message: str) -> None:
    """One line on stderr for a failure that must not stop the job (it is never swallowed silently)."""
    print(f"[styleshot] warning: {message}", file=sys.stderr)


# ---------------------------------------------------------------- store

class TrackingUnreachable(StyleshotError):
    """The tracking server did not answer for longer than `tracking.unreachable_s`."""


# Messages of a tracking server that cannot be reached (refused, reset, timed out, a proxy's 502-504).
UNREACHABLE_MARKS = ("connection refused", "max retries exceeded", "failed to establish a new connection",
                     "timed out", "connection aborted", "connection reset", "remote end closed",
                     "bad gateway", "service unavailable", "gateway timeout")
# (uri, seconds) of the server this process logs to, set by `open_client`: how long `retry` waits for it
_SERVER: dict = {"uri": None, "unreachable_s": 120.0}


def unreachable(exc: BaseException) -> bool:
    return any(mark in str(exc).lower() for mark in UNREACHABLE_MARKS)


def retry(fn: Callable, attempts: int = 12, patient: bool = True):
    """Call `fn`, retrying with backoff while sqlite reports a lock (parallel jobs on one file) and, `patient`,
    while the tracking server cannot be reached, for `tracking.unreachable_s` in all: then one sentence
    (`TrackingUnreachable`)."""
    locked, deadline, pause = 0, None, 1.0
    while True:
        try:
            return fn()
        except Exception as exc:  # noqa: BLE001 - only lock errors and an unreachable server are retried
            if "locked" in str(exc).lower() and locked < attempts - 1:
                time.sleep(min(0.05 * 2**locked, 2.0))
                locked += 1
                continue
            if not unreachable(exc) or _SERVER["uri"] is None:
                raise
            deadline = deadline or time.monotonic() + (_SERVER["unreachable_s"] if patient else 0.0)
            if time.monotonic() >= deadline:
                reason = str(exc).strip().splitlines()[0][:160]
                raise TrackingUnreachable(f"The tracking server at {_SERVER['uri']} could not be reached for "
                                          f"{_SERVER['unreachable_s']:.0f} s (tracking.unreachable_s): {reason}") from None
            time.sleep(min(pause, max(0.0, deadline - time.monotonic())))
            pause = min(pause * 2, 15.0)


def open_client(tcfg):
    """An MlflowClient for `tracking.uri`, checked to open, or one sentence saying why not."""
    from mlflow.tracking import MlflowClient

    uri = tcfg.uri
    if not uri and tcfg.get("name") == "server":
        raise StyleshotError("tracking=server reads MLFLOW_TRACKING_URI, which is not set: export it "
                             "(e.g. MLFLOW_TRACKING_URI=http://127.0.0.1:5000) or pass tracking.uri=...")
    if not uri:
        raise StyleshotError("tracking.uri is empty: give an MLflow URI or use tracking=none.")
    if (db := sqlite_path(uri)) is not None:
        try:
            db.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StyleshotError(f"tracking.uri '{uri}' cannot be opened: {exc.strerror} ({db.parent}).") from None
    saved = {k: os.environ.get(k) for k in ("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "MLFLOW_HTTP_REQUEST_TIMEOUT")}
    os.environ.setdefault("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "0")
    os.environ.setdefault("MLFLOW_HTTP_REQUEST_TIMEOUT", "5")
    try:
        client = MlflowClient(tracking_uri=uri)
        retry(lambda: client.search_experiments(max_results=1))
    except Exception as exc:  # noqa: BLE001 - any failure to open is the same user error
        reason = str(exc).strip().splitlines()[0][:200] if str(exc).strip() else type(exc).__name__
        raise StyleshotError(f"tracking.uri '{uri}' cannot be opened: {reason}") from None
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    if uri.startswith(("http://", "https://")):  # a server: `retry` waits for it, with MLflow's own retries off
        os.environ.setdefault("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "0")
        os.environ.setdefault("MLFLOW_HTTP_REQUEST_TIMEOUT", "30")
        _SERVER.update(uri=uri, unreachable_s=float(tcfg.get("unreachable_s", 120.0)))
    return client


def sqlite_path(uri: str | None) -> Path | None:
    """The database file of an `sqlite:///PATH` tracking URI, or None for any other store."""
    prefix = "sqlite:///"
    return Path(uri[len(prefix):]) if uri and uri.startswith(prefix) else None


def experiment_id(client, tcfg, env_name: str) -> str:
    """The id of the env's experiment, created once, its artifacts under `tracking.artifact_location`;
    unset, beside an sqlite store's database (`<its folder>/artifacts`), so a store named by
    `tracking.uri` holds its own artifacts whatever the launch directory, or where a server keeps them."""
    name = f"{tcfg.experiment_prefix}-{env_name}"
    exp = retry(lambda: client.get_experiment_by_name(name))
    if exp is not None:
        return exp.experiment_id
    root = tcfg.artifact_location
    if not root and (db := sqlite_path(tcfg.uri)) is not None:
        root = db.parent / "artifacts"
    location = Path(root, name).absolute().as_uri() if root else None
    try:
        return retry(lambda: client.create_experiment(name, artifact_location=location))
    except Exception:  # noqa: BLE001 - another process created it first
        exp = retry(lambda: client.get_experiment_by_name(name))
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
    def log_checkpoint(self, path) -> None: ...


class Run:
    """One MLflow run, driven through the client (never the fluent stack).

    A `resumable` run (the build of a base policy or an expert) holds its metrics back until the next `log_checkpoint`,
    which logs the training state under `resume/` and beats the lease's heartbeat: the store never
    holds metrics past the last checkpoint, so a resumed run continues its steps with nothing twice.
    """

    def __init__(self, client, run_id: str, resumable: bool = False, uri: str | None = None, env_cfg=None,
                 slot: str | None = None):
        self.client, self.run_id, self.resumable = client, run_id, resumable
        self.uri, self.env_cfg = uri, env_cfg  # with both, a logged policy.pt is also the run's MLflow Model
        self.slot = slot  # the resume slot last completed (a resumed run: its tag)
        self._held: list = []
        self._logged: dict = {}  # a resumed run: the last step the store holds of each metric

    def skip_logged(self) -> None:
        """A resumed run: from now on, a metric at a step the store already holds for it is not logged again
        (what ran before the checkpoint, a target logged at step 0, is not logged twice)."""
        keys = retry(lambda: self.client.get_run(self.run_id)).data.metrics
        self._logged = {key: max(m.step for m in retry(lambda: self.client.get_metric_history(self.run_id, key)))
                        for key in keys}

    def log_metrics(self, metrics: dict, step: int) -> None:
        from mlflow.entities import Metric

        now = int(time.time() * 1000)
        items = [Metric(k, float(v), now, int(step)) for k, v in metrics.items() if int(step) > self._logged.get(k, -1)]
        if self.resumable:
            self._held += items
            return
        retry(lambda: self.client.log_batch(self.run_id, metrics=items))  # MLflow splits it into batches

    def flush_metrics(self) -> None:
        """Log the metrics held back since the last checkpoint."""
        items, self._held = self._held, []
        if items:
            retry(lambda: self.client.log_batch(self.run_id, metrics=items))

    def log_checkpoint(self, path) -> None:
        """A resumable run's training state, into the slot the last complete one is not in
        (`resume/<slot>/`); then, in one batch, the metrics held since the last one, the slot's tag and a
        heartbeat: the store never names a half-uploaded state, nor holds metrics past the named one.
        Ctrl-C and SIGTERM wait for its end."""
        from mlflow.entities import RunTag

        from styleshot.interrupts import failpoint, interrupts_held

        if not self.resumable:
            return
        slot = RESUME_SLOTS[1] if self.slot == RESUME_SLOTS[0] else RESUME_SLOTS[0]
        with interrupts_held():
            self.log_artifact(path, f"{RESUME_DIR}/{slot}")
            failpoint("upload")  # the fault-injection test's kill: the state uploaded, not yet named
            items, self._held = self._held, []
            tags = [RunTag(RESUME_TAG, slot), RunTag(HEARTBEAT_TAG, f"{time.time():.0f}")]
            retry(lambda: self.client.log_batch(self.run_id, metrics=items, tags=tags))
            self.slot = slot

    def log_params(self, params: dict) -> None:
        """Params as MLflow stores them: keys up to 250 characters, values up to 6,000."""
        from mlflow.entities import Param

        items = [Param(k[:250], str(v)[:6000]) for k, v in params.items()]
        retry(lambda: self.client.log_batch(self.run_id, params=items))

    def set_tags(self, tags: dict) -> None:
        from mlflow.entities import RunTag

        items = [RunTag(k, str(v)[:5000]) for k, v in tags.items()]
        retry(lambda: self.client.log_batch(self.run_id, tags=items))

    def log_artifact(self, path, artifact_path: str | None = None) -> None:
        """Upload `path`; the run's own policy.pt is logged as its MLflow Model too (`store.models`)."""
        retry(lambda: self.client.log_artifact(self.run_id, str(path), artifact_path))
        if Path(path).name == POLICY_FILE and artifact_path is None and self.env_cfg is not None:
            from styleshot.store.models import log_policy_model

            info = retry(lambda: log_policy_model(self.uri, self.run_id, path, self.env_cfg))
            self.set_tags({MODEL_TAG: info.model_uri})

    def log_artifacts(self, path, artifact_path: str | None = None) -> None:
        retry(lambda: self.client.log_artifacts(self.run_id, str(path), artifact_path))

    def metric_history(self, key: str) -> list[tuple[int, float]]:
        """(step, value) of every logged value of `key`, by step."""
        self.flush_metrics()
        return sorted((m.step, m.value) for m in retry(lambda: self.client.get_metric_history(self.run_id, key)))

    def end(self, status: str, patient: bool = True) -> None:
        retry(lambda: self.client.set_terminated(self.run_id, status), patient=patient)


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


# The packages whose versions every run records (`styleshot.version.<package>` tags).
RECORDED_PACKAGES = ("torch", "torchrl", "tensordict", "gymnasium", "mujoco", "mlflow", "hydra-core", "overcooked",
                     "numpy", "scikit-learn", "pettingzoo")


@functools.cache
def package_version(name: str) -> str:
    """An installed package's version, or "absent"."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(name)
    except PackageNotFoundError:
        return "absent"


def git_dirty() -> bool | None:
    """Whether the styleshot checkout that runs has uncommitted changes to tracked files (None: not a checkout)."""
    try:
        out = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=Path(__file__).resolve().parent,
                             capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return bool(out.stdout.strip()) if out.returncode == 0 else None


def run_tags(cfg, stage: str, info: dict, content_key: str | None) -> dict:
    tags = {STAGE_TAG: stage, "styleshot.profile": cfg.profile.name, "styleshot.seed": cfg.seed}
    tags |= {f"styleshot.version.{name}": package_version(name) for name in RECORDED_PACKAGES}
    commit = git_commit()
    if commit:
        tags["mlflow.source.git.commit"] = commit
        tags["styleshot.git.dirty"] = str(git_dirty()).lower()
    if info:
        tags["hydra.overrides"] = " ".join(info["overrides"]) or "(none)"
        tags.update({f"choices.{k}": v for k, v in info["choices"].items()})
    if content_key:
        tags[KEY_TAG] = content_key
    return tags


@functools.cache
def _file_digest(path: str, size: int, mtime_ns: int) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()[:16]


def log_dataset_input(path, context: str, run, name: str | None = None) -> None:
    """Record the HDF5 file at `path` as an MLflow dataset input (`mlflow.data`) of `run`: the UI's
    Dataset column then names it (`name`, else the file's stem), with its digest (a hash of the file)
    and `context` (training, demo). Tracking off (a NullRun): nothing."""
    if not isinstance(run, Run):
        return
    from mlflow.data.meta_dataset import MetaDataset
    from mlflow.data.sources import LocalArtifactDatasetSource
    from mlflow.entities import DatasetInput, InputTag

    path = Path(path).resolve()
    stat = path.stat()
    dataset = MetaDataset(LocalArtifactDatasetSource(str(path)), name=name or path.stem,
                          digest=_file_digest(str(path), stat.st_size, stat.st_mtime_ns))
    entry = DatasetInput(dataset._to_mlflow_entity(), tags=[InputTag("mlflow.data.context", context)])
    try:
        retry(lambda: run.client.log_inputs(run.run_id, datasets=[entry]))
    except Exception as exc:  # noqa: BLE001 - lineage must not fail the job that read the data
        warn(f"could not log dataset {path.name} as an input of run {run.run_id}: {exc}")


# What a job asks for but a prerequisite built for it does not depend on: left out of its params.
JOB_ONLY_KEYS = ("stage", "style", "schedule", "reward", "finetune", "evaluate", "resume")


class LostLease(Exception):
    """Another process claimed the same build first (`cache.claim`): this one waits for it instead,
    and leaves the run it opened alone."""


def lease_tags() -> dict:
    """This process's lease on a run it runs: host, pid, and a first heartbeat."""
    import socket

    return {LEASE_HOST_TAG: socket.gethostname(), LEASE_PID_TAG: str(os.getpid()), HEARTBEAT_TAG: f"{time.time():.0f}"}


@contextlib.contextmanager
def heartbeat(run, every_s: float) -> Iterator[None]:
    """Refresh `run`'s lease heartbeat every `every_s` seconds from a daemon thread while the block runs,
    so that other hosts see a run that logs no checkpoint (a dataset, a fine-tune, a sweep) as alive."""
    stop = threading.Event()

    def beat():
        while not stop.wait(every_s):
            try:
                run.set_tags({HEARTBEAT_TAG: f"{time.time():.0f}"})
            except Exception as exc:  # noqa: BLE001 - a missed beat must not end the build
                warn(f"could not refresh the lease heartbeat of run {run.run_id}: {exc}")

    thread = threading.Thread(target=beat, name=f"heartbeat-{run.run_id[:8]}", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(timeout=30)


def lease_alive(tags: dict, timeout_s: float) -> bool:
    """Whether the process holding a RUNNING run's lease may still be alive: its last heartbeat is younger
    than `timeout_s` and, on this host, its pid exists too (a hung process, or a pid reused by another
    one, stops beating; a run without a lease: dead)."""
    import socket

    heartbeat = float(tags.get(HEARTBEAT_TAG, "0") or 0)
    if time.time() - heartbeat >= timeout_s:
        return False
    if tags.get(LEASE_HOST_TAG) == socket.gethostname():
        try:
            os.kill(int(tags.get(LEASE_PID_TAG, "0")), 0)
        except (ProcessLookupError, ValueError):
            return False
        except PermissionError:  # another user's live process
            return True
        return int(tags.get(LEASE_PID_TAG, "0")) > 0
    return True


def holds_lease(tags: dict) -> bool:
    """Whether a run's lease names this process: this host and this pid."""
    import socket

    return tags.get(LEASE_HOST_TAG) == socket.gethostname() and tags.get(LEASE_PID_TAG) == str(os.getpid())


def close_dead_runs(client, runs: list, timeout_s: float) -> list[str]:
    """Close as KILLED each RUNNING run of `runs` whose lease is dead (`lease_alive`), and say so; the ids
    closed. A run without a lease (logged before every run carried one) is left alone: nothing tells
    whether its process lives."""
    from styleshot.console import say

    closed = []
    for run in runs:
        tags = run.data.tags
        if run.info.status != "RUNNING" or LEASE_HOST_TAG not in tags or lease_alive(tags, timeout_s):
            continue
        retry(lambda: client.set_terminated(run.info.run_id, "KILLED"))
        say(f"run {run.info.run_id[:8]} was left RUNNING by a process that is gone: closed as KILLED")
        closed.append(run.info.run_id)
    return closed


def running_runs(client, exp_id: str) -> list:
    """The experiment's runs whose status is RUNNING (alive or not)."""
    return retry(lambda: client.search_runs([exp_id], filter_string="attributes.status = 'RUNNING'", max_results=1000))


@contextlib.contextmanager
def start_run(cfg, stage: str, content_key: str | None = None, resume_run_id: str | None = None,
              name: str | None = None, prerequisite: dict | None = None,
              resumable: bool = False) -> Iterator[Run | NullRun]:
    """A run for one job, ended in `finally`: FINISHED, or FAILED on error.

    Every run carries a lease (host, pid, heartbeat), and a daemon thread refreshes its heartbeat every
    tracking.lease_timeout_s / 3 while it runs, so a run on another host never looks dead while it is not.
    Before a new run is created, the experiment's runs whose lease is dead are closed KILLED (`close_dead_runs`).

    `resumable` (the build of a base policy or an expert): the run holds its
    metrics until each checkpoint (`Run.log_checkpoint`); if it does not finish, what it held past its
    last checkpoint is dropped, so resuming from that checkpoint logs every step once.

    `prerequisite` ({param: value}, e.g. {"expert.style": "smooth"}) marks a run built for another
    job: top-level (never a sweep's child), logging its own config without the job's `style.*`,
    `reward.*`, ... (`JOB_ONLY_KEYS`), and those values as params and `styleshot.<param>` tags.
    Its wall time, less the prerequisites built inside it, is logged (`wall_time_s`) and printed.
    """
    if not cfg.tracking.enabled:
        with timed(stage):
            yield NullRun()
        return
    client = open_client(cfg.tracking)
    info = hydra_info() if prerequisite is None else {}
    if resume_run_id:
        try:
            resumed = retry(lambda: client.get_run(resume_run_id))
        except Exception:  # noqa: BLE001
            raise StyleshotError(f"The checkpoint's MLflow run {resume_run_id} is not in tracking.uri '{cfg.tracking.uri}'.") from None
        run = Run(client, resume_run_id, resumable, cfg.tracking.uri, cfg.env, slot=resumed.data.tags.get(RESUME_TAG))
        run.skip_logged()
        tags = lease_tags()
        parent, earlier = sweep_parent_id(info) if prerequisite is None else None, resumed.data.tags.get(PARENT_TAG)
        if parent and parent != earlier:  # a job resumed by a rerun sweep belongs to the sweep that finishes it
            tags |= {PARENT_TAG: parent} | ({RESUMED_FROM_SWEEP_TAG: earlier} if earlier else {})
        run.set_tags(tags)  # before it is RUNNING again, so no other process reads it as dead
        retry(lambda: client.update_run(resume_run_id, status="RUNNING"))
    else:
        exp_id = experiment_id(client, cfg.tracking, cfg.env.name)
        close_dead_runs(client, running_runs(client, exp_id), cfg.tracking.lease_timeout_s)
        tags = run_tags(cfg, stage, info, content_key) | lease_tags()
        params = flatten(cfg)
        if prerequisite is None:
            parent = sweep_parent_id(info)
            if parent:
                tags[PARENT_TAG] = parent
        else:
            params = {k: v for k, v in params.items() if k.split(".")[0] not in JOB_ONLY_KEYS} | prerequisite
            tags |= {f"styleshot.{k}": v for k, v in prerequisite.items()}
        run_name = name or _run_name(stage, info, cfg)
        mlflow_run = retry(lambda: client.create_run(exp_id, run_name=run_name, tags={k: str(v) for k, v in tags.items()}))
        run = Run(client, mlflow_run.info.run_id, resumable, cfg.tracking.uri, cfg.env)
        run.log_params(params)
    status, reachable = "FAILED", True
    try:
        if stage == "finetune" and cfg.style.get("kind") == "demo" and cfg.style.get("demo"):
            log_dataset_input(cfg.style.demo, "demo", run)  # the one demonstration the target is inferred from
        with heartbeat(run, cfg.tracking.lease_timeout_s / 3), timed(stage, run.run_id) as own:
            yield run
        run.log_metrics({"wall_time_s": own()}, step=0)
        run.flush_metrics()
        status = "FINISHED"
    except KeyboardInterrupt:  # Ctrl-C, or SIGTERM through `interrupts.catch_interrupts`
        status = "KILLED"
        raise
    except LostLease:  # the run is another process's (resumed) or an empty claim the caller deletes
        status = None
        raise
    except TrackingUnreachable:  # one more try to end it FAILED, not another wait
        reachable = False
        raise
    finally:
        if reachable and info.get("output_dir") and (Path(info["output_dir"]) / ".hydra").is_dir():
            try:
                run.log_artifacts(Path(info["output_dir"]) / ".hydra", ".hydra")
            except Exception as exc:  # noqa: BLE001 - the run's status matters more than its config copy
                warn(f"could not log the job's .hydra folder to run {run.run_id}: {exc}")
        if status is not None:
            try:
                run.end(status, patient=reachable)
            except TrackingUnreachable:
                warn(f"run {run.run_id} could not be ended {status}: the next job started on this store closes it "
                     "KILLED once its lease is dead")


def _run_name(stage: str, info: dict, cfg) -> str:
    extra = [o for o in info.get("overrides", []) if not o.startswith(("stage=", "profile=", "tracking"))]
    return f"{stage}-{cfg.env.name}-" + (",".join(extra)[:200] if extra else f"seed={cfg.seed}")


# ---------------------------------------------------------------- sweeps

def sweep_run_name(stage: str, overrides: list[str]) -> str:
    """A sweep parent's name: its stage, its recipe (an `experiment=` override), the second it started and a
    random suffix, so that two sweeps started in the same second are told apart in the UI."""
    recipe = [o.split("=", 1)[1] for o in overrides if o.startswith("experiment=")]
    return "-".join(["sweep", stage, *recipe, time.strftime("%Y%m%d-%H%M%S"), os.urandom(2).hex()])


def refuse_a_sweep_dir_in_use(client, sweep_dir: Path, timeout_s: float) -> None:
    """One sentence, before anything is written, when `sweep_dir` already names the parent run of a sweep that
    is still running (RUNNING with a live lease in this store): the two sweeps would share its job folders and
    its parent file, and one sweep's children would be filed under the other's parent."""
    path = sweep_dir / PARENT_FILE
    if not path.is_file():
        return
    other = path.read_text().strip()
    try:
        run = retry(lambda: client.get_run(other))
    except Exception:  # noqa: BLE001 - another store's sweep, or one deleted: nothing here to tell
        return
    if run.info.status == "RUNNING" and lease_alive(run.data.tags, timeout_s):
        raise StyleshotError(
            f"hydra.sweep.dir '{sweep_dir}' is in use by sweep run {other[:8]}, still running "
            f"(pid {run.data.tags.get(LEASE_PID_TAG, '?')} on {run.data.tags.get(LEASE_HOST_TAG, '?')}): "
            "give this sweep a folder of its own (the default is named to the microsecond).")


class SweepCallback(Callback):
    """Creates a sweep's parent run before its jobs start and ends it when they are done."""

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        if not config.tracking.enabled:
            return
        client = open_client(config.tracking)
        sweep_dir = Path(config.hydra.sweep.dir)
        try:
            refuse_a_sweep_dir_in_use(client, sweep_dir, config.tracking.lease_timeout_s)
        except StyleshotError as exc:  # Hydra turns a callback's exception into a warning and launches anyway
            print(f"error: {exc}", file=sys.stderr)
            sys.exit(2)
        exp_id = experiment_id(client, config.tracking, config.env.name)  # once, before parallel jobs
        overrides = list(config.hydra.overrides.task)
        tags = {SWEEP_TAG: "true", STAGE_TAG: config.stage, "hydra.overrides": " ".join(overrides) or "(none)",
                "hydra.sweep.dir": str(config.hydra.sweep.dir)} | lease_tags()
        commit = git_commit()
        if commit:
            tags["mlflow.source.git.commit"] = commit
        run = retry(lambda: client.create_run(exp_id, run_name=sweep_run_name(config.stage, overrides), tags=tags))
        run_id = run.info.run_id
        sweep_dir.mkdir(parents=True, exist_ok=True)
        (sweep_dir / PARENT_FILE).write_text(run_id)
        os.environ["STYLESHOT_PARENT_RUN_ID"] = run_id
        beating = contextlib.ExitStack()
        beating.enter_context(heartbeat(Run(client, run_id), config.tracking.lease_timeout_s / 3))
        _OPEN_SWEEPS.append((config.tracking.uri, run_id, config.tracking.lease_timeout_s, beating))

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        close_open_sweeps()


def close_open_sweeps(failed: bool = False, killed: bool = False) -> None:
    """End every parent run this process opened: KILLED if the sweep was interrupted, FAILED if a
    job failed or a child never finished, else FINISHED. A child left RUNNING by a worker that is gone
    (joblib's workers are killed with the sweep) is closed KILLED first, after up to CHILD_EXIT_WAIT_S
    for an interrupted sweep's workers to exit; a child whose process may live (on another host) is left."""
    if not _OPEN_SWEEPS:
        return
    from mlflow.tracking import MlflowClient

    while _OPEN_SWEEPS:
        uri, run_id, timeout_s, beating = _OPEN_SWEEPS.pop()
        try:
            beating.close()
            client = MlflowClient(tracking_uri=uri)
            parent = retry(lambda: client.get_run(run_id))
            if parent.info.status != "RUNNING":
                continue
            deadline = time.time() + (CHILD_EXIT_WAIT_S if failed or killed else 0.0)
            while True:
                children = retry(lambda: client.search_runs(
                    [parent.info.experiment_id], filter_string=f"tags.`{PARENT_TAG}` = '{run_id}'"))
                if close_dead_runs(client, children, timeout_s):
                    continue  # read their status again
                if time.time() >= deadline or all(c.info.status != "RUNNING" for c in children):
                    break
                time.sleep(0.5)
            ok = not failed and bool(children) and all(c.info.status == "FINISHED" for c in children)
            status = "KILLED" if killed else "FINISHED" if ok else "FAILED"
            retry(lambda: client.set_terminated(run_id, status))
        except Exception as exc:  # noqa: BLE001 - the other sweeps still get closed
            warn(f"could not close sweep run {run_id} in {uri}: {exc}")


atexit.register(close_open_sweeps)
