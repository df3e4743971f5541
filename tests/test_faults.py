"""Fault injection (`make test-faults`, which `.ci/run` calls): one smoke fine-tune job, which builds its base,
its four experts, the dataset and the discriminator into a fresh store, is killed at five points, SIGKILL and
SIGTERM in turn, and the same command is run again after each kill until it ends:

- during the base (SIGKILL to the job's process group, as a scheduler or the OOM killer ends a job);
- during an expert (SIGTERM to the job, as `kill PID`);
- during the collection, after its first style (SIGKILL);
- during the fine-tune (SIGTERM);
- during an upload: the fine-tune's checkpoint uploaded, not yet named by its tag (SIGKILL from the job itself,
  `styleshot.interrupts.failpoint`).

Then: one FINISHED run per content key, none left RUNNING, every metric step logged once, every killed build
resumed with no step lost, no key blocked. The figures land in `test-artifacts/faults.json` and are printed.
Not in the default run: about 4 min on the 2-core VM.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter

import pytest

from conftest import ROOT, all_runs, client_for, store_overrides
from styleshot.interrupts import FAILPOINT_ENV
from styleshot.store import tracking

BASE_FRAMES, EXPERT_FRAMES, FINETUNE_FRAMES = 2000, 1000, 1000  # 20, 10 and 50 batches, a checkpoint every 2
JOB = ["profile=smoke", "style=mix_0011", "seed=6", f"profile.budget.sac.total_frames={BASE_FRAMES}",
       f"profile.expert_frames={EXPERT_FRAMES}", f"profile.finetune.sac.total_frames={FINETUNE_FRAMES}",
       "profile.trajectories_per_style=40"]  # a collection of a few seconds a style, checkpointed after each
# (where, the stage whose run is under way, the signal, whether the kill waits for that run's first checkpoint)
KILLS = [("base", "pretrain", signal.SIGKILL, True), ("expert", "experts", signal.SIGTERM, True),
         ("collect", "collect", signal.SIGKILL, True), ("fine-tune", "finetune", signal.SIGTERM, True),
         ("upload", "finetune", signal.SIGKILL, None)]
RESUMABLE = {"pretrain": BASE_FRAMES, "experts": EXPERT_FRAMES, "collect": None, "finetune": FINETUNE_FRAMES}  # SAC's frames
REPORT = ROOT / "test-artifacts" / "faults.json"


def launch(tmp, failpoint: str | None = None) -> subprocess.Popen:
    env = {k: v for k, v in os.environ.items() if not k.startswith("STYLESHOT_")} | {"PYTHONWARNINGS": "ignore"}
    if failpoint:
        env[FAILPOINT_ENV] = failpoint
    log = open(tmp / f"job-{time.time_ns()}.log", "w")
    return subprocess.Popen([sys.executable, "-m", "styleshot.run", *JOB, *store_overrides(tmp)], cwd=tmp, env=env,
                            stdout=subprocess.DEVNULL, stderr=log, start_new_session=True)


def under_way(client, stage: str, checkpointed: bool):
    """The run of `stage` that is RUNNING (and, with `checkpointed`, has named a checkpoint), or None."""
    for run in all_runs(client):
        if run.info.status == "RUNNING" and run.data.tags.get("styleshot.stage") == stage \
                and (not checkpointed or tracking.RESUME_TAG in run.data.tags):
            return run
    return None


def wait_and_kill(proc, client, stage: str, signum, checkpointed: bool, wait_s: float = 900):
    """Send `signum` once a run of `stage` is under way; the run it hit."""
    deadline = time.time() + wait_s
    while time.time() < deadline and proc.poll() is None:
        run = under_way(client, stage, checkpointed)
        if run is not None:
            os.killpg(proc.pid, signum) if signum == signal.SIGKILL else proc.send_signal(signum)
            proc.wait(timeout=300)
            return run
        time.sleep(0.1)
    pytest.fail(f"the job ended or took over {wait_s} s before a {stage} run was under way (exit {proc.poll()})")


def job_logs(tmp) -> str:
    return "\n".join(p.read_text() for p in sorted(tmp.glob("job-*.log")))


@pytest.mark.faults
def test_a_chain_killed_at_five_points_is_finished_by_rerunning_the_same_command(tmp_path):
    client = client_for(tmp_path)
    client.search_experiments()  # the store exists before the first job
    killed = []
    for where, stage, signum, checkpointed in KILLS:
        if checkpointed is None:  # the job kills itself between a checkpoint's upload and its tag
            proc = launch(tmp_path, failpoint="upload")
            assert proc.wait(timeout=900) == -signal.SIGKILL, job_logs(tmp_path)[-3000:]
            run = max((r for r in all_runs(client) if r.data.tags.get("styleshot.stage") == stage),
                      key=lambda r: r.info.start_time)
        else:
            proc = launch(tmp_path)
            run = wait_and_kill(proc, client, stage, signum, checkpointed)
        assert proc.returncode != 0
        killed.append((where, stage, run.info.run_id))
    final = launch(tmp_path)
    assert final.wait(timeout=1800) == 0, job_logs(tmp_path)[-3000:]
    logs = job_logs(tmp_path)
    assert "Traceback" not in logs, logs[-3000:]

    runs = {r.info.run_id: r for r in all_runs(client)}
    assert not [r for r in runs.values() if r.info.status == "RUNNING"]
    finished = Counter(r.data.tags.get("styleshot.content_key") for r in runs.values() if r.info.status == "FINISHED")
    keys = {r.data.tags.get("styleshot.content_key") for r in runs.values()}
    blocked = sorted(k for k in keys if finished[k] == 0)
    twice = sorted(k for k, n in finished.items() if n > 1)
    duplicate_steps, steps_lost, resumed = 0, 0, 0
    for run in runs.values():
        for key in run.data.metrics:
            steps = [m.step for m in client.get_metric_history(run.info.run_id, key)]
            duplicate_steps += len(steps) - len(set(steps))
    for where, stage, run_id in killed:
        run = runs[run_id]
        resumed += run.info.status == "FINISHED"
        if RESUMABLE[stage] is not None:  # a SAC loop: every batch's step, once
            steps = [m.step for m in client.get_metric_history(run_id, "train/fps")]
            steps_lost += len(set(range(steps[0], RESUMABLE[stage] + 1, steps[0])) - set(steps))
    figures = {"kills": len(killed), "signals": [signal.Signals(s).name for _, _, s, _ in KILLS],
               "points": [w for w, _, _ in killed], "resumable_kills": sum(s in RESUMABLE for _, s, _ in killed),
               "runs_resumed": resumed, "steps_lost": steps_lost, "duplicate_steps": duplicate_steps,
               "keys_blocked": len(blocked), "keys_finished_twice": len(twice), "keys": len(keys)}
    REPORT.parent.mkdir(exist_ok=True)
    REPORT.write_text(json.dumps(figures, indent=1))
    print(f"\nfaults: {json.dumps(figures)}")
    assert figures["runs_resumed"] == figures["resumable_kills"] == 5, figures
    assert steps_lost == duplicate_steps == 0 and not blocked and not twice, figures
