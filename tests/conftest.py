"""Shared fixtures: compose configs in-process, run the CLI in a subprocess, read an MLflow store."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "conf"
PROBES = ROOT / "experiments" / "probes" / "conf"  # the studies' own config tree (python -m styleshot.run --config-dir ...)
SMOKE = ["profile=smoke"]


def compose_cfg(overrides: list[str] | None = None, probes: bool = False, hydra: bool = False):
    """The composed config for `overrides` (no Hydra job: outputs go to the cwd) at the paper's fine-tune method
    unless they name one (`finetune/method=NAME`; the CLI tests and tests/test_methods.py run env=hopper's default,
    anchored); `probes`: with the studies' config tree on the search path, as `--config-dir experiments/probes/conf`
    puts it; `hydra`: with `hydra.*`."""
    from styleshot.config import register_configs

    register_configs()
    search = [f"hydra.searchpath=[file://{PROBES}]"] if probes else []
    with initialize_config_dir(str(CONF), version_base="1.3"):
        return compose("config", overrides=[*search, "finetune/method=paper", *(overrides or [])], return_hydra_config=hydra)


def store_overrides(tmp_path: Path) -> list[str]:
    return [f"tracking.uri=sqlite:///{tmp_path}/mlruns/mlflow.db",
            f"tracking.artifact_location={tmp_path}/mlruns/artifacts"]


def run_cli(args: list[str], cwd: Path, module: str = "styleshot.run", timeout: int = 600) -> subprocess.CompletedProcess:
    """`python -m styleshot.run ARGS` launched from `cwd` (so its default store is cwd/mlruns)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("STYLESHOT_") and k != "MLFLOW_TRACKING_URI"}
    env["PYTHONWARNINGS"] = "ignore"
    return subprocess.run([sys.executable, "-m", module, *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def run_recipe_and_report(experiment: str, sweep: list[str], tmp: Path, out_name: str) -> str:
    """`python -m styleshot.run experiment=EXPERIMENT profile=smoke -m SWEEP` into the store at `tmp` (one graded
    episode, no video), then `python -m styleshot.report sweep=last --out tmp/OUT_NAME`: the report's text."""
    out = run_cli([f"experiment={experiment}", *SMOKE, *store_overrides(tmp), "-m", *sweep,
                   "profile.video=false", "profile.eval_episodes=1"], cwd=tmp)
    assert out.returncode == 0, out.stderr[-3000:]
    rep = run_cli(["sweep=last", f"tracking.uri=sqlite:///{tmp}/mlruns/mlflow.db", "--out", str(tmp / out_name)], cwd=tmp,
                  module="styleshot.report")
    assert rep.returncode == 0, rep.stderr[-3000:]
    return (tmp / out_name).read_text()


def gif_frames(path) -> list:
    """The frames of a GIF file, as RGB arrays."""
    import numpy as np
    from PIL import Image, ImageSequence

    with Image.open(path) as im:
        return [np.asarray(frame.convert("RGB")) for frame in ImageSequence.Iterator(im)]


def client_for(tmp_path: Path):
    from mlflow.tracking import MlflowClient

    return MlflowClient(tracking_uri=f"sqlite:///{tmp_path}/mlruns/mlflow.db")


def all_runs(client):
    exps = [e.experiment_id for e in client.search_experiments()]
    return client.search_runs(exps) if exps else []


@pytest.fixture
def in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("STYLESHOT_LAUNCH_DIR", str(tmp_path))
    return tmp_path


def check_kept_weights(client, run, cfg, result, floor: float) -> int:
    """A keep_best fine-tune's choice, checked against its logged selection scores: every periodic evaluation and the
    last weights were scored (`select/*`), the kept frames are those the rule picks among them and the starting weights
    (the highest cos of the sampled view among the weights that keep `floor` x the base's return in both views), and
    the saved policy, graded on the selection episodes again, reproduces the kept scores. Returns the kept frames."""
    from styleshot.grading import grade, load_policy
    from styleshot.stages import discriminator
    from styleshot.stages.finetune import SELECTION_SEED_OFFSET

    series = lambda key: {m.step: m.value for m in client.get_metric_history(run.info.run_id, key)}  # noqa: E731
    cos, sampled, mode = (series(f"select/{k}") for k in ("reward_disc/style_cos", "return", "deterministic/return"))
    assert sorted(sampled) == sorted(mode) == sorted(cos) and max(cos) == result["frames"]
    m = run.data.metrics
    base_sampled, base_mode = m["select/base/return"], m["select/base/deterministic/return"]
    share = {s: min(sampled[s] / max(base_sampled, 1e-8), mode[s] / max(base_mode, 1e-8)) for s in cos}
    assert m["select/last_return_share"] == pytest.approx(share[max(cos)])
    assert min(cos) == 0 and (sampled[0], mode[0]) == pytest.approx((base_sampled, base_mode))  # the start: the base's own
    keeps = [s for s in cos if share[s] >= floor]  # the starting weights keep it
    expected = max(keeps, key=lambda s: (cos[s], -s))
    assert m["select/kept_frames"] == expected
    actor = load_policy(result["policy"], cfg, result["actor"].spec["action"] if cfg.env.name != "overcooked" else None)
    again = grade(actor, cfg, {"reward_disc": discriminator.ensure(cfg)}, result["target"], cfg.seed + SELECTION_SEED_OFFSET,
                  "select")
    assert again["select/reward_disc/style_cos"] == pytest.approx(cos[expected], abs=1e-6)
    assert again["select/return"] == pytest.approx(sampled[expected], rel=1e-6, abs=1e-9)
    return expected


def runs_by_stage(client, before: str | None = None) -> dict:
    """The store's runs by their `styleshot.stage` tag (only those started before ms-time `before`)."""
    out = {}
    for r in all_runs(client):
        if before is None or r.info.start_time <= int(before):
            out.setdefault(r.data.tags["styleshot.stage"], []).append(r)
    return out


@pytest.fixture(scope="session")
def chain(tmp_path_factory):
    """One `stage=discriminator profile=smoke` job, which builds the whole chain into a fresh store;
    its experts are built two at a time in worker processes (`profile.expert_jobs=2`).

    Yields (store dir, its cfg, the job's result); `chain_end` in the store dir holds the time the
    job ended (ms), so tests can tell the chain's runs from the ones they add.
    """
    import time

    from styleshot.run import dispatch

    tmp = tmp_path_factory.mktemp("chain")
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp)
        mp.setenv("STYLESHOT_LAUNCH_DIR", str(tmp))
        cfg = compose_cfg(["stage=discriminator", *SMOKE, *store_overrides(tmp), "profile.expert_jobs=2"])
        result = dispatch(cfg)
        (tmp / "chain_end").write_text(str(int(time.time() * 1000)))
        yield tmp, cfg, result


def pytest_collection_modifyitems(items):
    """`make test` runs on two pytest-xdist workers with `--dist loadgroup`: each file is one group, so
    its module fixtures are built once, and every test of the session's `chain` store is in one group,
    so the chain is built once too."""
    for item in items:
        defs = item._fixtureinfo.name2fixturedefs.get("chain")
        uses_session_chain = bool(defs) and defs[-1].scope == "session"
        item.add_marker(pytest.mark.xdist_group("chain" if uses_session_chain else item.path.name))


def free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@contextlib.contextmanager
def mlflow_server(root: Path, port: int | None = None):
    """`mlflow server` (the package's CLI) on loopback, sqlite under `root`, its own artifact root, until the
    block ends: yields (URL, process)."""
    import time
    import urllib.request

    port = port or free_port()
    env = os.environ | {"MLFLOW_DISABLE_TELEMETRY": "true"}
    with open(root / "server.log", "a") as log:
        proc = subprocess.Popen([sys.executable, "-m", "mlflow", "server", "--backend-store-uri", f"sqlite:///{root}/mlflow.db",
                                 "--artifacts-destination", str(root / "artifacts"), "--host", "127.0.0.1", "--port", str(port),
                                 "--workers", "1"],
                                cwd=root, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        url = f"http://127.0.0.1:{port}"
        deadline = time.time() + 120
        try:
            while True:
                try:
                    with urllib.request.urlopen(f"{url}/health", timeout=5) as response:
                        if response.read().strip() == b"OK":
                            break
                except OSError:
                    pass
                assert proc.poll() is None and time.time() < deadline, (root / "server.log").read_text()[-3000:]
                time.sleep(0.5)
            yield url, proc
        finally:
            stop_server(proc)


def stop_server(proc) -> None:
    """End an `mlflow_server` and its workers (its own process group)."""
    import signal

    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


REWARD_KEYS = (("next", "reward"), ("next", "env_reward"), ("next", "style_reward"))


@contextlib.contextmanager
def recording_rewards(module_class, reward_key=("next", "reward")):
    """While open, every call of `module_class.forward` (a TorchRL loss or value estimator) on a
    style fine-tune's batch keeps that batch's rewards: yields the list it fills. Patching the
    class leaves the config, and so every prerequisite's content key, as it was."""
    seen, forward = [], module_class.forward

    def recording(self, tensordict, *args, **kwargs):
        if ("next", "env_reward") in tensordict.keys(True):
            seen.append(tensordict.select(*REWARD_KEYS, reward_key, strict=False).clone())
        return forward(self, tensordict, *args, **kwargs)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(module_class, "forward", recording)
        yield seen
