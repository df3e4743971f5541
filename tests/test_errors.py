"""Bad input from the command line: one clear sentence, a non-zero exit, no run left RUNNING."""

from __future__ import annotations

import pytest

from conftest import all_runs, client_for, run_cli

BASE = ["stage=pretrain", "profile=smoke"]

ONE_SENTENCE = [
    (["style=selfish"], "Unknown style 'selfish' for this env: expected one of smooth, energy, posture, speed."),
    (["style=vector", "style.vector=[1,0]"], "style.vector has 2 entries but this env has 4 styles"),
    (["style=vector", "style.vector=[0,0,0,0]"], "style.vector is all zeros"),
    (["resume=/no/such/checkpoint.pt"], "Checkpoint '/no/such/checkpoint.pt' does not exist"),
    (["tracking.uri=bogus://nowhere"], "tracking.uri 'bogus://nowhere' cannot be opened"),
    (["tracking.uri=http://127.0.0.1:9"], "tracking.uri 'http://127.0.0.1:9' cannot be opened"),
    (["stage=evaluate"], "stage=evaluate needs evaluate.policy=PATH"),
    (["stage=experts", "algo=ppo"], "stage=experts fine-tunes the SAC base policy: use algo=sac, not algo=ppo."),
]


def assert_no_running_runs(tmp_path):
    if (tmp_path / "mlruns" / "mlflow.db").exists():
        assert all(r.info.status != "RUNNING" for r in all_runs(client_for(tmp_path)))


@pytest.mark.parametrize("args,message", ONE_SENTENCE, ids=[a[-1] for a, _ in ONE_SENTENCE])
def test_bad_input_is_one_sentence(args, message, tmp_path):
    out = run_cli([*BASE, *args], cwd=tmp_path)
    lines = [line for line in out.stderr.splitlines() if line.strip()]
    assert out.returncode == 2, out.stderr
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], out.stderr
    assert lines[0].rstrip().endswith((".", ")")) or "cannot be opened" in lines[0]
    assert "Traceback" not in out.stderr
    assert_no_running_runs(tmp_path)


@pytest.mark.parametrize("args,message", [
    (["env=nope"], "error: Unknown env 'nope': expected one of hopper, overcooked."),
    (["algo=nope"], "error: Unknown algo 'nope': expected one of ppo, sac."),
    (["style=nope"], "error: Unknown style 'nope': expected one of cooperative, demo,"),
    (["-m", "algo=sac,nope"], "error: Unknown algo 'nope': expected one of ppo, sac."),
])
def test_unknown_group_option_is_named_with_the_valid_ones(args, message, tmp_path):
    out = run_cli([*BASE, *args], cwd=tmp_path)
    lines = [line for line in out.stderr.splitlines() if line.strip()]
    assert out.returncode == 2 and len(lines) == 1 and lines[0].startswith(message), out.stderr
    assert not (tmp_path / "mlruns").exists()


def test_a_typo_in_a_key_is_hydras_schema_error(tmp_path):
    out = run_cli([*BASE, "algo.batch_sz=3"], cwd=tmp_path)
    assert out.returncode == 1 and "Key 'batch_sz' not in 'SACConfig'" in out.stderr
    assert "Traceback" not in out.stderr


def test_resume_from_a_policy_or_a_broken_file_is_one_sentence(tmp_path):
    import torch

    policy = tmp_path / "policy.pt"
    torch.save({"kind": "policy", "algo": "sac"}, policy)
    broken = tmp_path / "broken.pt"
    broken.write_bytes(b"not a checkpoint")
    for path, message in [(policy, "holds a policy, not a training state"), (broken, "could not be read")]:
        out = run_cli([*BASE, "tracking=none", f"resume={path}"], cwd=tmp_path)
        lines = [line for line in out.stderr.splitlines() if line.strip()]
        assert out.returncode == 2 and len(lines) == 1 and message in lines[0], out.stderr
