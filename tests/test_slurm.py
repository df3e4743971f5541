"""A real one-node SLURM cluster (Debian's slurm-wlm 22.05: munged, slurmctld, slurmd, slurmdbd on its own
MariaDB, all on loopback; `tests/slurm/cluster.sh`) runs `hydra/launcher=slurm` sweeps that log to a real
`mlflow server`, as the README's cluster lines run them.

Alone: `make test-slurm` (the script installs the Debian packages where they are missing, and the fixture stops
the daemons after); `.ci/run` calls it after `make test`. Not in the default run (3–4 min on the 2-core VM), but for
the check that the README's cluster lines are the ones it runs.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from conftest import ROOT, all_runs, mlflow_server
from styleshot.store import tracking

CLUSTER = ROOT / "tests" / "slurm" / "cluster.sh"
# The README's cluster line, at smoke, on this node's partition, one core and 4 GB a job (two jobs fit at once).
SLURM_SWEEP = ["tracking=server", "hydra/launcher=slurm", "hydra.launcher.partition=cpu", "hydra.launcher.cpus_per_task=1",
               "hydra.launcher.mem_gb=4", "hydra.launcher.timeout_min=20", "threads=1"]
CANCELLED_FRAMES = 3000  # a smoke base checkpointed every 200 frames: cancelled after its first, well before its end


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """The cluster up for this module: yields the environment its clients need (SLURM_CONF)."""
    root = tmp_path_factory.mktemp("slurm")
    up = subprocess.run(["bash", str(CLUSTER), "up", str(root)], capture_output=True, text=True, timeout=900)
    assert up.returncode == 0, up.stdout[-2000:] + up.stderr[-2000:]
    try:
        yield os.environ | {"SLURM_CONF": str(root / "slurm.conf")}
    finally:
        subprocess.run(["bash", str(CLUSTER), "down", str(root)], capture_output=True, timeout=120)


@pytest.fixture
def server(tmp_path):
    """`mlflow server` on a free loopback port for one test: (URL, an MlflowClient on it)."""
    from mlflow.tracking import MlflowClient

    root = tmp_path / "server"
    root.mkdir()
    with mlflow_server(root) as (url, _):
        yield url, MlflowClient(url)


def sweep_env(cluster: dict, url: str) -> dict:
    env = {k: v for k, v in cluster.items() if not k.startswith("STYLESHOT_")}
    return env | {"MLFLOW_TRACKING_URI": url, "MLFLOW_DISABLE_TELEMETRY": "true", "PYTHONWARNINGS": "ignore"}


def sweep_cmd(*overrides: str) -> list[str]:
    return [sys.executable, "-m", "styleshot.run", "stage=pretrain", "profile=smoke", *SLURM_SWEEP, *overrides]


def accounted(cluster: dict, job_ids: list[str], wait_s: float = 120) -> dict:
    """{job id: state} from SLURM's accounting (sacct, as submitit reads it), array tasks included, once no
    task is pending or running any more (a job's result is written before its process exits)."""
    deadline = time.time() + wait_s
    while True:
        out = subprocess.run(["sacct", "-n", "-X", "--parsable2", "-o", "JobID,State", "-j", ",".join(job_ids)],
                             env=cluster, capture_output=True, text=True, check=True).stdout
        states = dict(line.split("|")[:2] for line in out.splitlines() if line)
        if not {"PENDING", "RUNNING", "COMPLETING"} & set(states.values()) or time.time() > deadline:
            return states
        time.sleep(1)


def slurm_job_ids(tmp_path) -> list[str]:
    """The SLURM ids submitit gave this sweep's jobs (its folders under the sweep dir)."""
    return sorted({p.name.split("_")[0] for p in tmp_path.glob("multirun/**/.submitit/*") if p.name[0].isdigit()})


def sweep_children(client, parent_marker: str = "styleshot.sweep"):
    runs = all_runs(client)
    parents = [r for r in runs if r.data.tags.get(parent_marker) == "true"]
    return parents, {p.info.run_id: [r for r in runs if r.data.tags.get("mlflow.parentRunId") == p.info.run_id]
                     for p in parents}


def test_the_readmes_cluster_lines_are_the_ones_make_test_slurm_runs():
    readme = (ROOT / "README.md").read_text().replace("\\\n    ", "")
    line = " ".join(["python -m styleshot.run", *sweep_cmd()[3:], "-m", "seed=1,2"])
    assert line in readme, line
    assert "scancel JOBID" in readme
    assert "make test-slurm" in (ROOT / ".ci" / "run").read_text()


@pytest.mark.slurm
def test_a_two_job_sweep_runs_through_a_real_slurm_node_into_one_parent(cluster, server, tmp_path):
    url, client = server
    out = subprocess.run(sweep_cmd("-m", "seed=1,2"), cwd=tmp_path, env=sweep_env(cluster, url),
                         capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    (parent,), children = sweep_children(client)
    kids = children[parent.info.run_id]
    assert parent.info.status == "FINISHED"
    assert len(kids) == 2 and {k.info.status for k in kids} == {"FINISHED"}
    assert sorted(k.data.params["seed"] for k in kids) == ["1", "2"]
    assert all(k.data.tags.get("styleshot.stage") == "pretrain" and "eval/return" in k.data.metrics for k in kids)
    ids = slurm_job_ids(tmp_path)
    assert ids, "submitit left no job folder: the sweep did not go through sbatch"
    states = accounted(cluster, ids)
    assert len(states) == 2 and set(states.values()) == {"COMPLETED"}, states  # one array job, two tasks
    spans = sorted((k.info.start_time, k.info.end_time) for k in kids)
    assert spans[0][1] > spans[1][0], "the node ran the two one-core jobs one after the other"


@pytest.mark.slurm
def test_a_job_cancelled_by_scancel_mid_build_ends_killed_and_the_same_sweep_resumes_it(cluster, server, tmp_path):
    """scancel (SIGTERM from slurmd, then SIGKILL after KillWait) while the base is building: its run ends KILLED;
    the same sweep command again resumes that run from its checkpoint into one FINISHED run, each step once."""
    url, client = server
    cmd = sweep_cmd(f"profile.budget.sac.total_frames={CANCELLED_FRAMES}", "-m", "seed=4")
    env = sweep_env(cluster, url)
    driver = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)

    def building():
        return [r for r in all_runs(client) if r.data.tags.get("styleshot.stage") == "pretrain"
                and "styleshot.sweep" not in r.data.tags and tracking.RESUME_TAG in r.data.tags]

    deadline = time.time() + 600
    while not building() and time.time() < deadline and driver.poll() is None:
        time.sleep(1)
    assert building(), "the job did not checkpoint its base within 600 s"
    (job_id,) = slurm_job_ids(tmp_path)
    subprocess.run(["scancel", job_id], env=env, check=True)
    try:
        driver.communicate(timeout=300)  # the launcher reads the job's end from sacct and stops the sweep
    except subprocess.TimeoutExpired:
        driver.send_signal(signal.SIGTERM)
        driver.communicate(timeout=60)
        pytest.fail("the sweep driver did not notice its cancelled job within 300 s")
    (cancelled,) = building()
    assert client.get_run(cancelled.info.run_id).info.status == "KILLED"
    assert all(state.startswith("CANCELLED") for state in accounted(cluster, [job_id]).values())

    out = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    (run,) = [r for r in all_runs(client) if r.data.tags.get("styleshot.stage") == "pretrain" and "styleshot.sweep" not in r.data.tags]
    assert run.info.run_id == cancelled.info.run_id and run.info.status == "FINISHED"
    steps = [m.step for m in client.get_metric_history(run.info.run_id, "train/fps")]
    assert steps == list(range(100, CANCELLED_FRAMES + 1, 100))
    parents, children = sweep_children(client)
    first, rerun = sorted(parents, key=lambda p: p.info.start_time)
    assert first.info.status == "FAILED" and rerun.info.status == "FINISHED"
    assert [c.info.run_id for c in children[rerun.info.run_id]] == [run.info.run_id]  # it finished it
    assert run.data.tags[tracking.RESUMED_FROM_SWEEP_TAG] == first.info.run_id
