"""Seed sweeps under the basic, joblib and submitit_local launchers: one parent, three children."""

from __future__ import annotations

import os
import subprocess

import pytest

from conftest import ROOT, all_runs, client_for, run_cli

SWEEP = ["stage=pretrain", "env=hopper", "algo=sac", "profile=smoke", "-m", "seed=42,56,73"]


def sweep_runs(tmp_path):
    client = client_for(tmp_path)
    runs = all_runs(client)
    parents = [r for r in runs if r.data.tags.get("styleshot.sweep") == "true"]
    assert len(parents) == 1, [r.info.run_name for r in runs]
    children = [r for r in runs if r.data.tags.get("mlflow.parentRunId") == parents[0].info.run_id]
    return client, parents[0], children


def check_sweep(tmp_path, launcher: str):
    client, parent, children = sweep_runs(tmp_path)
    assert parent.info.status == "FINISHED"
    assert len(children) == 3 and all(c.info.status == "FINISHED" for c in children)
    assert sorted(c.data.params["seed"] for c in children) == ["42", "56", "73"]
    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    for child in children:
        tags = child.data.tags
        assert tags["choices.algo"] == "sac" and tags["choices.profile"] == "smoke"
        assert f"seed={child.data.params['seed']}" in tags["hydra.overrides"]
        if commit:
            assert tags["mlflow.source.git.commit"] == commit
        for key in ["train/episode_return", "train/loss_actor", "train/loss_qvalue", "train/fps", "eval/return"]:
            assert key in child.data.metrics, key
        artifacts = {a.path for a in client.list_artifacts(child.info.run_id)}
        assert {"checkpoint.pt", "policy.pt", ".hydra"} <= artifacts
        assert {a.path for a in client.list_artifacts(child.info.run_id, ".hydra")} >= {".hydra/config.yaml", ".hydra/overrides.yaml"}
    assert parent.data.tags["hydra.overrides"].endswith("seed=42,56,73")
    return children


@pytest.fixture(scope="module")
def basic_sweep(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("basic")
    out = run_cli(SWEEP, cwd=tmp)  # the user's form: overrides on both sides of -m
    assert out.returncode == 0, out.stderr[-3000:]
    assert "mlflow ui --backend-store-uri sqlite:///" in out.stdout
    return tmp


@pytest.mark.long
def test_basic_launcher_sweep_nests_three_children(basic_sweep):
    check_sweep(basic_sweep, "basic")


@pytest.mark.long
def test_report_prints_mean_and_std_over_seeds(basic_sweep):
    out_md = basic_sweep / "results" / "seeds.md"
    out = run_cli(["sweep=last", "--out", str(out_md)], cwd=basic_sweep, module="styleshot.report")
    assert out.returncode == 0, out.stderr
    _, _, children = sweep_runs(basic_sweep)
    values = [c.data.metrics["eval/return"] for c in children]
    mean = sum(values) / 3
    table = [line for line in out.stdout.splitlines() if line.startswith("| 42,56,73")]
    assert len(table) == 1 and "3/3" in table[0] and f"{mean:.4g} ±" in table[0]
    assert out_md.read_text().count("| 42,56,73") == 1
    csv = out_md.with_suffix(".csv").read_text().splitlines()
    assert csv[0].startswith("seeds,finished,n,eval/return mean") and len(csv) == 2
    by_id = run_cli([f"sweep={children[0].data.tags['mlflow.parentRunId']}"], cwd=basic_sweep, module="styleshot.report")
    assert by_id.returncode == 0 and table[0] in by_id.stdout
    bad = run_cli(["sweep=nope"], cwd=basic_sweep, module="styleshot.report")
    assert bad.returncode == 2 and bad.stderr.strip() == "error: No run with id 'nope' in this store: pass sweep=last or a sweep's run id."


@pytest.mark.long
def test_joblib_launcher_runs_two_at_once(tmp_path):
    out = run_cli([*SWEEP, "hydra/launcher=joblib", "hydra.launcher.n_jobs=2"], cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "database is locked" not in out.stderr
    children = check_sweep(tmp_path, "joblib")
    spans = sorted((c.info.start_time, c.info.end_time) for c in children)
    assert any(a[1] > b[0] for a, b in zip(spans, spans[1:])), "no two jobs overlapped"


@pytest.mark.slow  # 30 s: the SLURM code path through local subprocesses (`make test-slow`)
def test_submitit_local_launcher_nests_the_same_way(tmp_path):
    out = run_cli([*SWEEP, "hydra/launcher=submitit_local", "hydra.launcher.timeout_min=10"], cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    check_sweep(tmp_path, "submitit_local")


@pytest.mark.long
def test_a_failing_job_leaves_its_parent_ended(tmp_path):
    # weight_decay=-1 makes Adam raise inside the job, after its run has started.
    out = run_cli(["stage=pretrain", "profile=smoke", "-m", "+algo.optim.optimizer.weight_decay=0,-1"], cwd=tmp_path)
    assert out.returncode != 0
    _, parent, children = sweep_runs(tmp_path)
    assert parent.info.status == "FAILED"
    status = {c.data.params["algo.optim.optimizer.weight_decay"]: c.info.status for c in children}
    assert status == {"0": "FINISHED", "-1": "FAILED"}


def test_the_slurm_launcher_preset_composes_into_valid_submitit_parameters(tmp_path, monkeypatch):
    """`hydra/launcher=slurm` composes onto submitit's SlurmLauncher, and every knob is one that
    submitit's SLURM executor accepts (built as Hydra's launcher builds it; a fake `srun` on PATH)."""
    import submitit
    from omegaconf import OmegaConf

    from conftest import CONF
    from hydra import compose, initialize_config_dir
    from styleshot.config import register_configs

    register_configs()
    with initialize_config_dir(str(CONF), version_base="1.3"):
        cfg = compose("config", overrides=["hydra/launcher=slurm", "hydra.launcher.partition=gpu",
                                           "hydra.launcher.array_parallelism=4"], return_hydra_config=True)
    launcher = OmegaConf.to_container(cfg.hydra.launcher, resolve=False)
    assert launcher.pop("_target_") == "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"
    assert launcher["partition"] == "gpu" and launcher["array_parallelism"] == 4
    assert {"timeout_min", "cpus_per_task", "gpus_per_node", "mem_gb", "setup"} <= set(launcher)
    (tmp_path / "srun").write_text("#!/bin/sh\nexit 0\n")
    (tmp_path / "srun").chmod(0o755)
    monkeypatch.setenv("PATH", f"{tmp_path}:{os.environ['PATH']}")
    executor = submitit.AutoExecutor(folder=tmp_path / "submitit", cluster="slurm",
                                     slurm_max_num_timeout=launcher.pop("max_num_timeout"))
    launcher.pop("submitit_folder")
    base = {"timeout_min", "cpus_per_task", "gpus_per_node", "tasks_per_node", "mem_gb", "nodes", "name", "stderr_to_stdout"}
    executor.update_parameters(**{k if k in base else f"slurm_{k}": v for k, v in launcher.items()})  # raises on an unknown knob
    params = executor._executor.parameters
    assert params["partition"] == "gpu" and params["cpus_per_task"] == 2 and params["time"] == 240
