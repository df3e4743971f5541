"""Content keys, prerequisite reuse under a lock, and the MLflow helpers."""

from __future__ import annotations

import threading

import pytest
import torch
from omegaconf import OmegaConf

from conftest import SMOKE, all_runs, client_for, compose_cfg, run_cli, runs_by_stage, store_overrides
from styleshot import StyleshotError
from styleshot.stages import pretrain
from styleshot.store import cache, tracking


def test_content_key_is_a_merkle_hash_of_its_inputs():
    base = dict(stage="pretrain", sub_config={"a": 1}, upstream=["u1"], env_name="hopper", profile="smoke")
    key = cache.content_key(**base)
    assert key == cache.content_key(**base)
    for change in [{"sub_config": {"a": 2}}, {"upstream": ["u2"]}, {"profile": "quick"}]:
        assert cache.content_key(**{**base, **change}) != key, change


def test_a_key_changes_with_the_versions_of_the_libraries_that_compute_it(monkeypatch):
    """A torch or MuJoCo upgrade rebuilds Hopper's stages; an Overcooked upgrade does not."""
    base = dict(stage="pretrain", sub_config={"a": 1}, upstream=[], env_name="hopper", profile="smoke")
    key = cache.content_key(**base)
    assert {"torch", "torchrl", "mujoco", "gymnasium"} <= set(cache.library_versions("hopper"))
    real = tracking.package_version.__wrapped__
    for package, changes in [("torch", True), ("mujoco", True), ("overcooked", False)]:
        cache.library_versions.cache_clear()
        monkeypatch.setattr(cache, "package_version", lambda name, p=package: "9.9" if name == p else real(name))
        assert (cache.content_key(**base) != key) == changes, package
    cache.library_versions.cache_clear()
    monkeypatch.undo()
    assert cache.content_key(**base) == key


def test_prerequisite_key_uses_pipeline_seed_not_job_seed():
    a = compose_cfg(["seed=1", *SMOKE])
    b = compose_cfg(["seed=2", *SMOKE])
    assert pretrain.content_key(a, a.pipeline.seed) == pretrain.content_key(b, b.pipeline.seed)
    c = compose_cfg(["seed=1", "pipeline.seed=7", *SMOKE])
    assert pretrain.content_key(c, c.pipeline.seed) != pretrain.content_key(a, a.pipeline.seed)
    d = compose_cfg(["seed=1", "pipeline.seed=${seed}", *SMOKE])
    assert d.pipeline.seed == 1
    assert pretrain.content_key(compose_cfg(["profile=quick"]), 42) != pretrain.content_key(compose_cfg(SMOKE), 42)


def build_folders() -> set:
    import tempfile
    from pathlib import Path

    return set(Path(tempfile.gettempdir()).glob("styleshot-pretrain-*"))


def test_second_identical_request_reuses_the_first_run(in_tmp, monkeypatch):
    import tempfile

    private = in_tmp / "tmp"  # this test's builds alone: the other pytest-xdist worker builds in /tmp meanwhile
    private.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(private))
    cfg = compose_cfg(["seed=5", *SMOKE, *store_overrides(in_tmp)])
    before = build_folders()
    first = pretrain.ensure(cfg)
    client = client_for(in_tmp)
    (run,) = all_runs(client)
    assert run.data.tags["styleshot.content_key"] == pretrain.content_key(cfg, cfg.pipeline.seed)
    assert run.data.params["seed"] == "42"  # built with pipeline.seed, not the job's seed
    # Provenance: the libraries' versions, the commit and whether its tree had uncommitted changes.
    assert run.data.tags["styleshot.version.torch"] == torch.__version__
    assert {f"styleshot.version.{p}" for p in tracking.RECORDED_PACKAGES} <= set(run.data.tags)
    assert run.data.tags["styleshot.git.dirty"] == str(tracking.git_dirty()).lower() in ("true", "false")
    assert "mlflow.parentRunId" not in run.data.tags
    second = pretrain.ensure(compose_cfg(["seed=6", *SMOKE, *store_overrides(in_tmp)]))
    assert len(all_runs(client)) == 1
    a, b = torch.load(first, weights_only=True), torch.load(second, weights_only=True)
    assert all(torch.equal(a["actor"][k], b["actor"][k]) for k in a["actor"])
    # One local copy per artifact, in the store's downloads/ folder; the build's own folder is gone.
    assert first == second == in_tmp / "mlruns" / "downloads" / run.info.run_id / "policy.pt"
    assert sorted(p.name for p in first.parent.iterdir()) == ["policy.pt"]
    assert build_folders() == before == set()


def test_parallel_requests_build_once(in_tmp):
    cfg = compose_cfg([*SMOKE, *store_overrides(in_tmp)])
    paths, errors = [], []

    def request():
        try:
            paths.append(pretrain.ensure(cfg))
        except Exception as exc:  # noqa: BLE001
            errors.append(exc)

    threads = [threading.Thread(target=request) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and len(paths) == 2
    assert len(all_runs(client_for(in_tmp))) == 1


@pytest.mark.parametrize("uri", ["bogus://nowhere", "http://127.0.0.1:9"])
def test_unopenable_uri_is_one_sentence(uri):
    cfg = compose_cfg([f"tracking.uri={uri}"])
    with pytest.raises(StyleshotError, match=r"^tracking.uri '.*' cannot be opened"):
        tracking.open_client(cfg.tracking)


def test_flatten_gives_dotted_params():
    flat = tracking.flatten(compose_cfg(["seed=3"]))
    assert flat["seed"] == 3 and flat["algo.loss._target_"] == "torchrl.objectives.SACLoss"
    assert flat["env.styles"] == ["smooth", "energy", "posture", "speed"]
    assert all(len(k) <= 250 for k in flat)


def package_copy(tmp_path):
    """A copy of the styleshot package to edit, and a fingerprint of one stage's code in it."""
    import shutil
    from pathlib import Path

    import styleshot

    root = tmp_path / "styleshot"
    shutil.copytree(Path(styleshot.__file__).parent, root, ignore=shutil.ignore_patterns("__pycache__"))
    return root, lambda stage, env="hopper": cache.code_fingerprint(f"styleshot.stages.{stage}", env, root)


def test_a_stage_key_changes_with_the_code_it_runs_not_with_its_docstrings(tmp_path):
    root, fingerprint = package_copy(tmp_path)
    before = {stage: fingerprint(stage) for stage in ("pretrain", "experts", "collect", "discriminator")}
    assert before["pretrain"] == cache.code_fingerprint("styleshot.stages.pretrain", "hopper")  # the same code
    sac = root / "algos" / "sac.py"
    source = sac.read_text()
    # Docstrings, comments and output-neutral modules (tracking, plots, reports) leave every key as it was.
    sac.write_text(source.replace('"""SAC from TorchRL parts', '"""Reworded: SAC from TorchRL parts').replace(
        "# Keys the SAC loss reads", "# Reworded: keys the SAC loss reads"))
    (root / "store" / "tracking.py").write_text((root / "store" / "tracking.py").read_text() + "\nX = 1\n")
    cache.code_fingerprint.cache_clear()
    assert {stage: fingerprint(stage) for stage in before} == before
    # A change to the SAC update (imported by pretrain through the algorithm registry) changes every key
    # downstream of the base policy.
    assert source.count("total.backward()") == 1  # the edit below must hit the update
    sac.write_text(source.replace("total.backward()", "(2 * total).backward()"))
    cache.code_fingerprint.cache_clear()
    after = {stage: fingerprint(stage) for stage in before}
    assert all(after[stage] != before[stage] for stage in before), after
    # The other env's modules are left out: an Overcooked change keeps a Hopper key, not an Overcooked one.
    overcooked_before = fingerprint("pretrain", "overcooked")
    env = root / "envs" / "overcooked.py"
    env.write_text(env.read_text() + "\nY = 2\n")
    cache.code_fingerprint.cache_clear()
    assert fingerprint("pretrain") == after["pretrain"] and fingerprint("pretrain", "overcooked") != overcooked_before
    cache.code_fingerprint.cache_clear()


def _launch_and_terminate(args: list[str], cwd, wait_for, signum=None, client=None, act=None,
                          wait_s: float = 120) -> tuple[int, str]:
    """Start `python -m styleshot.run ARGS`, send `signum` (SIGTERM) once `wait_for(client)` holds (the store at
    `cwd`, or `client`'s; within `wait_s`), or call `act()` in its place; return (exit code, stderr)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    client = client or client_for(cwd)
    client.search_experiments()  # the store exists before the job, so no two processes create it
    env = {k: v for k, v in os.environ.items() if not k.startswith("STYLESHOT_")}
    # A shell's background jobs ignore SIGINT, and an ignored signal stays ignored in the child: the job
    # gets Ctrl-C's default, as from a terminal.
    proc = subprocess.Popen([sys.executable, "-m", "styleshot.run", *args], cwd=cwd, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline, ready = time.time() + wait_s, False
    while time.time() < deadline and proc.poll() is None and not ready:
        ready = wait_for(client)
        time.sleep(0 if ready else 0.5)
    assert proc.poll() is None, "the job ended before it could be terminated"
    assert ready, f"the job did not reach the point to terminate it at within {wait_s} s"
    act() if act is not None else proc.send_signal(signal.SIGTERM if signum is None else signum)
    _, stderr = proc.communicate(timeout=120)
    return proc.returncode, stderr


def _training(client) -> bool:
    """A job's run exists and has logged a training metric: it is inside the SAC loop."""
    return any(r.data.tags.get("styleshot.stage") == "pretrain" and "train/fps" in r.data.metrics
               and "styleshot.sweep" not in r.data.tags for r in all_runs(client))


KILLED_FRAMES = 1000  # checkpointed every 200 frames: killed after one, some batches before the end
KILLED_BASE = ["stage=pretrain", "profile=smoke", f"profile.budget.sac.total_frames={KILLED_FRAMES}", "seed=4"]


def _checkpointed(client) -> bool:
    """The base's run has logged a training state to resume from (and so its first metrics)."""
    runs = [r for r in all_runs(client) if r.data.tags.get("styleshot.stage") == "pretrain"]
    return bool(runs) and tracking.RESUME_TAG in runs[0].data.tags


def _resumed_once(tmp_path, stderr: str, client=None) -> None:
    """One pretrain run, FINISHED, the same one that was interrupted; each training step logged once,
    up to the budget; the final state counts the budget's frames once."""
    import torch

    client = client or client_for(tmp_path)
    (run,) = [r for r in all_runs(client) if r.data.tags.get("styleshot.stage") == "pretrain"]
    assert run.info.status == "FINISHED", stderr[-2000:]
    assert f"resuming run {run.info.run_id[:8]} from its checkpoint at" in stderr
    steps = [m.step for m in client.get_metric_history(run.info.run_id, "train/fps")]
    assert steps == sorted(set(steps)) == list(range(100, KILLED_FRAMES + 1, 100))
    evals = [m.step for m in client.get_metric_history(run.info.run_id, "eval/return")]
    assert evals and evals == sorted(set(evals))
    final = torch.load(client.download_artifacts(run.info.run_id, "checkpoint.pt", str(tmp_path)), weights_only=True)
    assert final["frames"] == final["buffer_len"] == KILLED_FRAMES and final["run_id"] == run.info.run_id


@pytest.mark.long
def test_a_base_build_killed_by_sigkill_is_resumed_by_the_same_command(tmp_path):
    """SIGKILL (no handler runs) mid-training leaves the run RUNNING; the same command again finds its
    lease dead (this host, its pid gone), closes it and resumes it from its last checkpoint."""
    import signal

    code, _ = _launch_and_terminate(KILLED_BASE, tmp_path, _checkpointed, signal.SIGKILL)
    assert code == -signal.SIGKILL
    (left,) = all_runs(client_for(tmp_path))
    assert left.info.status == "RUNNING" and left.data.tags["styleshot.lease.host"]
    out = run_cli(KILLED_BASE, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "was left RUNNING by a process that is gone: closed as KILLED" in out.stderr
    _resumed_once(tmp_path, out.stderr)


@pytest.mark.long
def test_ctrl_c_ends_the_base_killed_and_the_same_command_resumes_it(tmp_path):
    import signal

    code, stderr = _launch_and_terminate(KILLED_BASE, tmp_path, _checkpointed, signal.SIGINT)
    assert code == 130 and "Traceback" not in stderr, stderr[-2000:]
    (left,) = all_runs(client_for(tmp_path))
    assert left.info.status == "KILLED"
    out = run_cli(KILLED_BASE, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    _resumed_once(tmp_path, out.stderr)


@pytest.mark.long
def test_a_tracking_server_gone_for_unreachable_s_fails_the_job_in_one_sentence_and_the_rerun_resumes_it(tmp_path):
    """A real `mlflow server` stopped mid-build: the job waits tracking.unreachable_s, then exits 2 with one
    sentence and no traceback (its run cannot be ended: it stays RUNNING). With the server back, the same command
    closes that run KILLED (its pid is gone) and resumes it: one FINISHED run, each step logged once."""
    from mlflow.tracking import MlflowClient

    from conftest import free_port, mlflow_server, stop_server

    root, port = tmp_path / "server", free_port()
    root.mkdir()
    args = [*KILLED_BASE, f"tracking.uri=http://127.0.0.1:{port}", "tracking.unreachable_s=3"]
    with mlflow_server(root, port) as (url, server):
        code, stderr = _launch_and_terminate(args, tmp_path, _checkpointed, client=MlflowClient(url),
                                             act=lambda: stop_server(server))
    assert code == 2 and "Traceback" not in stderr, stderr[-2000:]
    assert stderr.strip().splitlines()[-1].startswith(
        f"error: The tracking server at {url} could not be reached for 3 s (tracking.unreachable_s): ")
    (left,) = all_runs(MlflowClient(f"sqlite:///{root}/mlflow.db"))  # the server's own database, read while it is down
    assert left.info.status == "RUNNING"
    with mlflow_server(root, port):
        out = run_cli(args, cwd=tmp_path)
        assert out.returncode == 0, out.stderr[-2000:]
        assert f"run {left.info.run_id[:8]} was left RUNNING by a process that is gone: closed as KILLED" in out.stderr
        _resumed_once(tmp_path, out.stderr, client=MlflowClient(url))


KILLED_FINETUNE = ["profile=smoke", "style=mix_0011", "profile.finetune.sac.total_frames=1000", "seed=4",
                   "finetune.probe.normalize=true", "finetune.start_kl=1.0"]  # 50 batches of 20 frames, checkpointed every 2


@pytest.mark.long
def test_a_fine_tune_killed_by_sigkill_is_resumed_by_the_same_command_into_one_run(chain):
    """SIGKILL mid-fine-tune (on the chain's store): the same command finds the job's run by its key (its lease
    dead), resumes it from its last checkpoint, with the style reward's running scale, and ends it FINISHED: one
    run, each step logged once, the step-0 target once."""
    import signal
    import time

    tmp, since = chain[0], int(time.time() * 1000)
    args = [*KILLED_FINETUNE, *store_overrides(tmp)]

    def ours(client):
        return [r for r in all_runs(client) if r.data.tags.get("styleshot.stage") == "finetune" and r.info.start_time >= since]

    code, _ = _launch_and_terminate(args, tmp, lambda c: bool(ours(c)) and tracking.RESUME_TAG in ours(c)[0].data.tags,
                                    signal.SIGKILL, wait_s=600)
    assert code == -signal.SIGKILL
    out = run_cli(args, cwd=tmp)
    assert out.returncode == 0, out.stderr[-2000:]
    client = client_for(tmp)
    (run,) = ours(client)
    assert run.info.status == "FINISHED"
    assert f"finetune {run.data.tags['styleshot.content_key'][:8]}: resuming run {run.info.run_id[:8]} from its checkpoint at" in out.stderr
    steps = [m.step for m in client.get_metric_history(run.info.run_id, "train/style_weight")]
    assert steps == list(range(20, 1001, 20))
    assert [m.step for m in client.get_metric_history(run.info.run_id, "target/smooth")] == [0]
    scales = [m.value for m in client.get_metric_history(run.info.run_id, "train/style_scale")]
    assert all(b != a for a, b in zip(scales, scales[1:]))  # the running scale goes on, never restarts at a batch's own
    kl = [m.step for m in client.get_metric_history(run.info.run_id, "train/start_kl")]  # the KL's start came back too
    assert kl == list(range(100, 1001, 20))


def test_a_lease_is_alive_while_its_heartbeat_is_recent_and_on_this_host_its_process_lives():
    """A live pid with a stale heartbeat is dead (hung, or the pid reused); a claim names host and pid."""
    import os
    import socket
    import time

    here = {tracking.LEASE_HOST_TAG: socket.gethostname(), tracking.HEARTBEAT_TAG: f"{time.time() - 30:.0f}"}
    assert tracking.lease_alive(here | {tracking.LEASE_PID_TAG: str(os.getpid())}, timeout_s=60)
    assert not tracking.lease_alive(here | {tracking.LEASE_PID_TAG: str(2 ** 22 + 12345)}, timeout_s=60)  # above pid_max
    stale = here | {tracking.HEARTBEAT_TAG: f"{time.time() - 90:.0f}", tracking.LEASE_PID_TAG: str(os.getpid())}
    assert not tracking.lease_alive(stale, timeout_s=60)
    assert tracking.holds_lease(here | {tracking.LEASE_PID_TAG: str(os.getpid())})
    assert not tracking.holds_lease({tracking.LEASE_HOST_TAG: "another-node", tracking.LEASE_PID_TAG: str(os.getpid())})
    there = {tracking.LEASE_HOST_TAG: "another-node", tracking.LEASE_PID_TAG: str(os.getpid())}
    assert tracking.lease_alive(there | {tracking.HEARTBEAT_TAG: f"{time.time() - 30:.0f}"}, timeout_s=60)
    assert not tracking.lease_alive(there | {tracking.HEARTBEAT_TAG: f"{time.time() - 90:.0f}"}, timeout_s=60)
    assert not tracking.lease_alive({}, timeout_s=60)  # a run from before leases: no process claims it


def test_a_wait_for_another_builder_ends_after_build_wait_s_naming_it(tmp_path):
    """A key whose build another live process holds: the job waits, says whom for, and after
    tracking.build_wait_s stops in one sentence naming that run, its host and its pid; it builds nothing."""
    import os
    import socket
    import time

    cfg = compose_cfg(["profile=smoke", *store_overrides(tmp_path), "tracking.build_wait_s=1", "tracking.lease_poll_s=0.2"])
    client = tracking.open_client(cfg.tracking)
    key = "w" * 20
    exp = tracking.experiment_id(client, cfg.tracking, cfg.env.name)
    rival = client.create_run(exp, tags={tracking.KEY_TAG: key, tracking.LEASE_HOST_TAG: socket.gethostname(),
                                         tracking.LEASE_PID_TAG: str(os.getpid()), tracking.HEARTBEAT_TAG: f"{time.time():.0f}"})
    built = []
    started = time.monotonic()
    with pytest.raises(StyleshotError) as err:
        cache.build_once(cfg, client, "pretrain", key, lambda run, out: built.append(out), {}, resumable=False)
    assert 1 <= time.monotonic() - started < 10 and not built
    assert str(err.value) == (f"pretrain wwwwwwww: run {rival.info.run_id[:8]} on {socket.gethostname()} (pid {os.getpid()}) "
                              "has been building it for longer than tracking.build_wait_s (1 s): stop that process, "
                              "or wait longer with a larger tracking.build_wait_s.")
    assert [r.info.run_id for r in all_runs(client)] == [rival.info.run_id]


def test_checkpoints_alternate_slots_named_with_their_metrics_and_an_unreadable_one_is_rebuilt_not_retried(tmp_path, capsys):
    """Each checkpoint goes to the slot the last complete one is not in; its held metrics and the tag naming it
    land together. A named state that cannot be read: one sentence naming the run, a fresh build, and the
    damaged run is never picked again."""
    cfg = compose_cfg(["profile=smoke", *store_overrides(tmp_path)])
    client = tracking.open_client(cfg.tracking)
    key, state = "c" * 20, tmp_path / "checkpoint.pt"
    torch.save({"kind": "train_state", "frames": 100}, state)
    with pytest.raises(RuntimeError):
        with tracking.start_run(cfg, "pretrain", content_key=key, prerequisite={}, resumable=True) as run:
            run.log_metrics({"train/x": 1.0}, step=100)
            assert not client.get_run(run.run_id).data.metrics  # held for its checkpoint
            run.log_checkpoint(state)
            first = client.get_run(run.run_id).data
            run.log_checkpoint(state)
            raise RuntimeError("the build fails")
    assert first.tags[tracking.RESUME_TAG] == "a" and first.metrics == {"train/x": 1.0}
    assert client.get_run(run.run_id).data.tags[tracking.RESUME_TAG] == "b"
    assert {f.path for f in client.list_artifacts(run.run_id, "resume")} == {"resume/a", "resume/b"}
    (tmp_path / "damaged").mkdir()
    (tmp_path / "damaged" / "checkpoint.pt").write_bytes(b"PK\x03\x04 truncated")
    client.log_artifact(run.run_id, str(tmp_path / "damaged" / "checkpoint.pt"), "resume/b")
    assert cache.resumable_run(client, cfg.tracking, cfg.env.name, key).info.run_id == run.run_id
    seen = []
    cache.build_once(cfg, client, "pretrain", key, lambda r, out, resume: seen.append((r.run_id, resume)), {}, resumable=True)
    assert f"run {run.run_id[:8]}'s checkpoint resume/b/checkpoint.pt cannot be read (" in capsys.readouterr().err
    ((built, resume),) = seen
    assert resume is None and built != run.run_id and client.get_run(built).info.status == "FINISHED"
    assert tracking.UNREADABLE_TAG in client.get_run(run.run_id).data.tags
    assert cache.resumable_run(client, cfg.tracking, cfg.env.name, key) is None


def test_a_claim_made_after_a_rival_finished_the_build_is_dropped(tmp_path):
    """The race two builders can run: B looks for a finished run, A finishes, B looks for a live one
    and finds none, and opens its own. B's claim sees A's finished run and drops its own."""
    from styleshot.store import cache

    cfg = compose_cfg(["profile=smoke", *store_overrides(tmp_path)])
    client = tracking.open_client(cfg.tracking)
    key = "k" * 20
    with tracking.start_run(cfg, "pretrain", content_key=key, prerequisite={}, resumable=True) as first:
        cache.claim(client, cfg.tracking, cfg.env.name, key, first, resumed=False)  # nobody else: it holds the build
    with pytest.raises(cache.LostLease) as lost:
        with tracking.start_run(cfg, "pretrain", content_key=key, prerequisite={}, resumable=True) as second:
            cache.claim(client, cfg.tracking, cfg.env.name, key, second, resumed=False)
    assert lost.value.args[0] == first.run_id


def test_without_tracking_a_resumable_build_runs_from_the_start(tmp_path):
    """tracking=none: a prerequisite is built in the process, and a resumable one (a base, an expert)
    gets no resume state (it raised a TypeError: a resumable build takes three arguments)."""
    calls = []

    def build(run, out_dir, state=...):
        calls.append(state)
        return out_dir

    cfg = compose_cfg(["profile=smoke", "tracking=none"])
    assert cache.ensure(cfg, "pretrain", "k" * 20, "checkpoint.pt", build, resumable=True).is_dir()
    assert cache.ensure(cfg, "collect", "k" * 20, "dataset.h5", lambda run, out_dir: build(run, out_dir)).is_dir()
    assert calls == [None, ...]


def test_a_leased_build_beats_its_heartbeat_while_it_runs(tmp_path):
    """A prerequisite's build that logs no checkpoint (a dataset, a discriminator) still refreshes its
    lease's heartbeat, every tracking.lease_timeout_s / 3, so another host does not take it for dead."""
    import time

    cfg = compose_cfg(["profile=smoke", *store_overrides(tmp_path), "tracking.lease_timeout_s=1.5"])
    client = tracking.open_client(cfg.tracking)
    with tracking.start_run(cfg, "collect", content_key="c" * 20, prerequisite={}) as run:
        first = float(client.get_run(run.run_id).data.tags[tracking.HEARTBEAT_TAG])
        time.sleep(2.5)
        later = float(client.get_run(run.run_id).data.tags[tracking.HEARTBEAT_TAG])
        assert later >= first + 1
        assert tracking.LEASE_PID_TAG in client.get_run(run.run_id).data.tags
    ended = time.time()
    time.sleep(3.0)  # the beat stops with the run: a beat since would read ended + 2.5 or later (±0.5, rounded)
    assert float(client.get_run(run.run_id).data.tags[tracking.HEARTBEAT_TAG]) < ended + 1.5


@pytest.mark.long
def test_two_builders_that_share_only_the_store_build_each_prerequisite_once(tmp_path):
    """Two machines: two `stage=collect` jobs at once on one store, each with its own lock folder (so
    the file lock cannot keep them apart). The leases do: one builds the base, each expert and the
    dataset (a build that is not resumable), the other waits for it (or, having opened a claim a moment
    later, drops it) and reuses the result."""
    import os
    import subprocess
    import sys

    client_for(tmp_path).search_experiments()
    env = {k: v for k, v in os.environ.items() if not k.startswith("STYLESHOT_") and k != "MLFLOW_TRACKING_URI"}
    procs = [subprocess.Popen([sys.executable, "-m", "styleshot.run", "stage=collect", "profile=smoke", "profile.expert_frames=300",
                               f"tracking.lock_dir={tmp_path}/locks-{host}", "tracking.lease_poll_s=1"],
                              cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
             for host in ("a", "b")]
    errs = [p.communicate(timeout=900)[1] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], errs[0][-1500:] + errs[1][-1500:]
    runs = runs_by_stage(client_for(tmp_path))
    built = {stage: [r for r in runs[stage] if "styleshot.content_key" in r.data.tags] for stage in ("pretrain", "experts", "collect")}
    assert [len(built[s]) for s in ("pretrain", "experts", "collect")] == [1, 4, 1], {k: len(v) for k, v in built.items()}
    assert all(r.info.status == "FINISHED" for r in runs["pretrain"] + runs["experts"] + runs["collect"])  # the jobs' own too
    assert len({r.data.tags["styleshot.content_key"] for r in built["experts"]}) == 4
    said = "\n".join(errs)
    assert "waiting for it" in said or "claimed it first" in said  # the two did meet


@pytest.mark.long
def test_sigterm_ends_the_job_and_its_sweep_killed_not_running(tmp_path):
    """`kill` (SIGTERM) mid-training, in a sweep: the child and the parent end KILLED; the sweep's
    second job never starts."""
    code, stderr = _launch_and_terminate(
        ["stage=pretrain", "profile=smoke", "profile.budget.sac.total_frames=200000", "-m", "seed=1,2"],
        tmp_path, _training)
    assert code == 130, stderr[-2000:]
    assert "interrupted" in stderr and "Traceback" not in stderr
    runs = all_runs(client_for(tmp_path))
    (parent,) = [r for r in runs if r.data.tags.get("styleshot.sweep") == "true"]
    children = [r for r in runs if r.data.tags.get("mlflow.parentRunId") == parent.info.run_id]
    assert parent.info.status == "KILLED"
    assert [c.info.status for c in children] == ["KILLED"]


@pytest.mark.long
def test_sigterm_to_a_joblib_sweep_ends_its_parent_and_its_workers_children_killed(tmp_path):
    """`kill` of a joblib sweep's launching process while both workers train: the workers are killed with
    it (no handler of theirs runs), and the parent closes their children KILLED before it ends KILLED
    itself; none is left RUNNING."""
    def both_training(client) -> bool:
        runs = [r for r in all_runs(client) if r.data.tags.get("mlflow.parentRunId")]
        return len(runs) == 2 and all("train/fps" in r.data.metrics for r in runs)

    code, stderr = _launch_and_terminate(
        ["stage=pretrain", "profile=smoke", "profile.budget.sac.total_frames=200000", "pipeline.seed=${seed}",
         "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", "-m", "seed=1,2"], tmp_path, both_training)
    assert code == 130, stderr[-2000:]
    runs = all_runs(client_for(tmp_path))
    (parent,) = [r for r in runs if r.data.tags.get("styleshot.sweep") == "true"]
    children = [r for r in runs if r.data.tags.get("mlflow.parentRunId") == parent.info.run_id]
    assert parent.info.status == "KILLED"
    assert sorted(c.info.status for c in children) == ["KILLED", "KILLED"], stderr[-2000:]


@pytest.mark.long
def test_a_sweep_rerun_after_sigterm_resumes_its_job_under_the_new_parent(tmp_path):
    """SIGTERM to a one-job sweep mid-build: the job's run and the parent end KILLED. The same sweep command again
    resumes that run from its checkpoint; it now belongs to the sweep that finished it (the new parent ends
    FINISHED with it as its child), and `styleshot.resumed_from_sweep` names the first."""
    import signal

    sweep = [*KILLED_BASE[:-1], "-m", "seed=4"]

    def job_checkpointed(client) -> bool:
        runs = [r for r in all_runs(client) if r.data.tags.get("styleshot.stage") == "pretrain" and "styleshot.sweep" not in r.data.tags]
        return bool(runs) and tracking.RESUME_TAG in runs[0].data.tags

    code, stderr = _launch_and_terminate(sweep, tmp_path, job_checkpointed, signal.SIGTERM)
    assert code != 0 and "Traceback" not in stderr, stderr[-2000:]
    out = run_cli(sweep, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    runs = all_runs(client_for(tmp_path))
    first, rerun = sorted((r for r in runs if r.data.tags.get("styleshot.sweep") == "true"), key=lambda r: r.info.start_time)
    (job,) = [r for r in runs if "styleshot.sweep" not in r.data.tags]
    assert first.info.status == "KILLED" and rerun.info.status == "FINISHED" and job.info.status == "FINISHED"
    assert job.data.tags[tracking.PARENT_TAG] == rerun.info.run_id
    assert job.data.tags[tracking.RESUMED_FROM_SWEEP_TAG] == first.info.run_id
    steps = [m.step for m in client_for(tmp_path).get_metric_history(job.info.run_id, "train/fps")]
    assert steps == list(range(100, KILLED_FRAMES + 1, 100))  # each step once


def test_a_run_left_running_by_a_dead_process_is_closed_by_the_next_run_started(tmp_path):
    """Every run carries a lease; starting a run closes KILLED the experiment's RUNNING runs whose lease is
    dead (this host: its pid gone; another host: no heartbeat for tracking.lease_timeout_s). A live lease,
    and a run from before leases (nothing says its process is gone), are left RUNNING."""
    import os
    import socket
    import time

    cfg = compose_cfg(["profile=smoke", *store_overrides(tmp_path), "tracking.lease_timeout_s=60"])
    client = tracking.open_client(cfg.tracking)
    exp = tracking.experiment_id(client, cfg.tracking, cfg.env.name)
    host = {tracking.LEASE_HOST_TAG: socket.gethostname(), tracking.HEARTBEAT_TAG: f"{time.time():.0f}"}
    far = {tracking.LEASE_HOST_TAG: "another-node", tracking.LEASE_PID_TAG: str(os.getpid())}
    leases = {"dead pid": host | {tracking.LEASE_PID_TAG: str(2 ** 22 + 12345)},  # above pid_max
              "stale heartbeat": far | {tracking.HEARTBEAT_TAG: f"{time.time() - 120:.0f}"},
              "live pid": host | {tracking.LEASE_PID_TAG: str(os.getpid())},
              "live pid, stale heartbeat": host | {tracking.LEASE_PID_TAG: str(os.getpid()),
                                                   tracking.HEARTBEAT_TAG: f"{time.time() - 120:.0f}"},
              "recent heartbeat": far | {tracking.HEARTBEAT_TAG: f"{time.time() - 10:.0f}"},
              "no lease": {}}
    ids = {name: client.create_run(exp, tags=tags).info.run_id for name, tags in leases.items()}
    with tracking.start_run(cfg, "finetune") as run:
        tags = client.get_run(run.run_id).data.tags
        assert tags[tracking.LEASE_PID_TAG] == str(os.getpid()) and tracking.HEARTBEAT_TAG in tags
    status = {name: client.get_run(run_id).info.status for name, run_id in ids.items()}
    assert status == {"dead pid": "KILLED", "stale heartbeat": "KILLED", "live pid": "RUNNING", "live pid, stale heartbeat": "KILLED",
                      "recent heartbeat": "RUNNING", "no lease": "RUNNING"}


def test_an_sqlite_store_named_by_its_uri_keeps_its_artifacts_beside_it(tmp_path, monkeypatch):
    """tracking.uri=sqlite:////elsewhere/mlflow.db from any launch directory: the artifacts go to
    /elsewhere/artifacts, not under the launch directory (where a deleted checkout took them along)."""
    store = tmp_path / "store"
    store.mkdir()
    monkeypatch.chdir(tmp_path)
    cfg = compose_cfg(["stage=pretrain", *SMOKE, "tracking=mlflow", f"tracking.uri=sqlite:///{store}/mlflow.db"])
    assert cfg.tracking.artifact_location is None
    client = tracking.open_client(cfg.tracking)
    exp = client.get_experiment(tracking.experiment_id(client, cfg.tracking, "hopper"))
    assert exp.artifact_location == (store / "artifacts" / "styleshot-hopper").as_uri()


def test_a_discriminator_run_names_the_dataset_it_was_fitted_on_as_an_mlflow_input(chain):
    """Lineage (the UI's Dataset column): the chain's discriminator job and the grader built as a
    prerequisite each hold the collect run's dataset.h5 as an MLflow dataset input, named by the
    collect key, with the file's digest; the runs that read no dataset (base, experts, collect) hold none."""
    import hashlib

    tmp = chain[0]
    client = client_for(tmp)
    runs = runs_by_stage(client, before=(tmp / "chain_end").read_text())
    (collect,) = runs["collect"]
    local = cache.cached_artifact(client, compose_cfg([*SMOKE, *store_overrides(tmp)]).tracking, collect.info.run_id, "dataset.h5")
    digest = hashlib.sha256(local.read_bytes()).hexdigest()[:16]
    key = collect.data.tags["styleshot.content_key"]
    for run in runs["discriminator"] + [grader_run(tmp)]:
        inputs = client.get_run(run.info.run_id).inputs.dataset_inputs
        assert [(i.dataset.name, i.dataset.digest) for i in inputs] == [(f"dataset-{key[:8]}", digest)]
        assert {t.key: t.value for t in inputs[0].tags}["mlflow.data.context"] == "training"
    for stage in ("pretrain", "experts", "collect"):
        assert all(not client.get_run(r.info.run_id).inputs.dataset_inputs for r in runs[stage]), stage


def test_every_trained_policy_is_its_runs_mlflow_model_that_predicts_the_actors_mode(chain):
    """The base, its candidates and each expert log their policy as an MLflow Model (the UI's Models column): the
    run's output, tagged with its models:/ URI, with a signature; `mlflow.pyfunc.load_model(uri).predict(obs)` returns
    the policy.pt actor's deterministic actions. Runs that train no policy (collect, discriminator) log none."""
    import mlflow
    import numpy as np
    import torch

    from styleshot.algos.common import action_sampler
    from styleshot.algos.registry import load_actor
    from styleshot.envs import make_env

    tmp, cfg, _ = chain
    client = client_for(tmp)
    runs = runs_by_stage(client, before=(tmp / "chain_end").read_text())
    obs = np.random.default_rng(0).normal(size=(5, 11)).astype(np.float32)
    env = make_env(cfg.env, seed=0)
    mlflow.set_tracking_uri(cfg.tracking.uri)
    for run in runs["pretrain"] + runs["experts"]:
        outputs = client.get_run(run.info.run_id).outputs.model_outputs
        uri = run.data.tags["styleshot.model_uri"]
        assert [f"models:/{o.model_id}" for o in outputs] == [uri]
        model = mlflow.pyfunc.load_model(uri)
        assert model.metadata.get_input_schema().inputs[0].shape == (-1, 11)
        policy = cache.cached_artifact(client, cfg.tracking, run.info.run_id, "policy.pt")
        mode = action_sampler(load_actor(policy, env.action_spec_unbatched), mode=True)
        with torch.no_grad():
            assert np.allclose(model.predict(obs), mode(torch.as_tensor(obs)).numpy(), atol=1e-6)
    for stage in ("collect", "discriminator"):
        assert all(not client.get_run(r.info.run_id).outputs.model_outputs for r in runs[stage]), stage
    assert len(runs["experts"]) == 4



def grader_run(tmp):
    """The chain store's grader run (built here if no fine-tune has built it yet)."""
    from styleshot.stages import discriminator

    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp)
        discriminator.ensure_grader(compose_cfg(["stage=finetune", *SMOKE, *store_overrides(tmp)]))
    (run,) = [r for r in all_runs(client_for(tmp)) if r.data.tags.get("styleshot.stage") == "discriminator"
              and r.data.params.get("discriminator.fit_on") == "heldout"
              and r.data.params.get("env.action_regime", "policy") == "mode_noise"]  # the default's, not the policy chain's
    return run


def test_two_sweeps_started_in_the_same_second_get_different_parent_names(tmp_path, monkeypatch):
    monkeypatch.setenv("STYLESHOT_PARENT_RUN_ID", "")  # the callback sets it; restored after the test
    cfg = compose_cfg([*SMOKE, *store_overrides(tmp_path)])
    OmegaConf.set_struct(cfg, False)
    callback = tracking.SweepCallback()
    monkeypatch.setattr(tracking.time, "strftime", lambda fmt, *a: "20261222-120000")  # one second for both
    for folder in ("sweep_a", "sweep_b"):
        cfg.hydra = {"overrides": {"task": ["experiment=fig6_unseen", "seed=1,2"]}, "sweep": {"dir": str(tmp_path / folder)}}
        callback.on_multirun_start(cfg)
    tracking.close_open_sweeps()
    names = [r.info.run_name for r in all_runs(client_for(tmp_path))]
    assert len(names) == 2 and names[0] != names[1], names
    assert all(n.startswith(f"sweep-{cfg.stage}-fig6_unseen-20261222-120000-") for n in names), names


def test_a_sweep_folder_in_use_by_a_running_sweep_is_refused_and_a_finished_ones_is_reused(tmp_path, monkeypatch, capsys):
    """Two sweeps given one explicit hydra.sweep.dir would share its parent file: the second is refused in one
    sentence while the first runs, and nothing of the first is touched; once the first has ended, the folder
    serves a new sweep."""
    monkeypatch.setenv("STYLESHOT_PARENT_RUN_ID", "")
    cfg = compose_cfg([*SMOKE, *store_overrides(tmp_path)])
    OmegaConf.set_struct(cfg, False)
    cfg.hydra = {"overrides": {"task": ["seed=1,2"]}, "sweep": {"dir": str(tmp_path / "shared")}}
    parent_file = tmp_path / "shared" / tracking.PARENT_FILE
    callback = tracking.SweepCallback()
    callback.on_multirun_start(cfg)
    first = parent_file.read_text()
    with pytest.raises(SystemExit) as refused:
        callback.on_multirun_start(cfg)
    assert refused.value.code == 2 and parent_file.read_text() == first
    (line,) = [ln for ln in capsys.readouterr().err.splitlines() if "hydra.sweep.dir" in ln]
    assert line.startswith(f"error: hydra.sweep.dir '{tmp_path / 'shared'}' is in use by sweep run {first[:8]}, still running"), line
    client = client_for(tmp_path)
    assert [r.info.status for r in all_runs(client)] == ["RUNNING"]
    tracking.close_open_sweeps()  # the first sweep ends (no children: FAILED), so its folder is free again
    callback.on_multirun_start(cfg)
    assert parent_file.read_text() != first
    tracking.close_open_sweeps()
    assert len(all_runs(client)) == 2
