"""The Hopper discriminator chain at smoke: base policy → experts → dataset → discriminator.

`stage=discriminator profile=smoke` alone builds every prerequisite through its content key; the
tests below read what one such job (the session's `chain` fixture) left behind in its MLflow store.
"""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from conftest import SMOKE, client_for, compose_cfg, run_cli, runs_by_stage, store_overrides
from styleshot import StyleshotError
from styleshot.data import read_dataset
from styleshot.discriminator.model import StyleDiscriminator
from styleshot.run import dispatch
from styleshot.stages import collect, discriminator

STYLES = ["smooth", "energy", "posture", "speed"]


def chain_end(tmp):
    return (tmp / "chain_end").read_text()


def chain_job(tmp):
    """The fixture's own stage=discriminator run."""
    (job,) = [r for r in runs_by_stage(client_for(tmp), before=chain_end(tmp))["discriminator"]]
    return job


def test_one_job_builds_the_whole_chain_once(chain):
    """The experts, built in two worker processes, are found again by the job's own content keys."""
    tmp, cfg, _ = chain
    stages = runs_by_stage(client_for(tmp), before=chain_end(tmp))
    assert {k: len(v) for k, v in stages.items()} == {"pretrain": 1, "experts": 4, "collect": 1, "discriminator": 1}
    assert all(r.info.status == "FINISHED" for v in stages.values() for r in v)
    (job,) = stages["discriminator"]
    assert job.data.tags["styleshot.content_key"] == discriminator.content_key(cfg, cfg.seed)


def test_prerequisite_runs_describe_themselves_not_the_job_that_built_them(chain):
    tmp, cfg, _ = chain
    stages = runs_by_stage(client_for(tmp), before=chain_end(tmp))
    experts = {r.data.tags["styleshot.expert.style"]: r for r in stages["experts"]}
    assert sorted(experts) == sorted(STYLES)
    for style, run in experts.items():
        assert run.data.params["expert.style"] == style and f"-{style}-" in run.info.run_name
    graders = runs_by_stage(client_for(tmp))["discriminator"]  # the fine-tune tests add the evaluation one
    for run in [*stages["pretrain"], *stages["experts"], *stages["collect"]]:
        assert not any(k.startswith(("style.", "reward.", "finetune.", "schedule.")) for k in run.data.params), run.info.run_name
        assert "stage" not in run.data.params  # the job's stage (discriminator) is not theirs
    for run in graders:
        if run.info.run_id != chain_job(tmp).info.run_id:  # a prerequisite discriminator
            family, fit_on = run.data.tags["styleshot.discriminator.family"], run.data.tags["styleshot.discriminator.fit_on"]
            assert f"-{family}-{fit_on}-" in run.info.run_name and run.data.params["discriminator.fit_on"] == fit_on


def test_the_dataset_holds_every_style_with_its_provenance(chain):
    tmp, cfg, _ = chain
    data = read_dataset(collect.ensure(cfg), env="hopper", styles=STYLES)
    assert data.config_key == collect.content_key(cfg)
    assert np.bincount(data.labels).tolist() == [cfg.profile.trajectories_per_style] * 4
    assert all(len(t) == cfg.profile.max_episode_steps for t in data.trajectories)
    # Stochastic rollouts: no two trajectories of one expert are the same.
    first = [t.actions for t in data.trajectories if t.style == "smooth"][:2]
    assert not np.allclose(first[0], first[1])


def test_the_discriminator_beats_chance_by_a_wide_margin(chain):
    tmp, cfg, result = chain
    job = chain_job(tmp)
    m = job.data.metrics
    assert m["test/accuracy"] >= 0.5, m["test/accuracy"]  # chance is 0.25 with four balanced styles
    assert m["train/accuracy"] >= m["test/accuracy"] - 0.05
    for split in ("train", "val", "test"):
        assert m[f"{split}/macro_f1"] == pytest.approx(result["reports"][split]["macro avg"]["f1-score"])
        assert m[f"{split}/log_loss"] > 0
        assert sum(m[f"{split}/support_{s}"] for s in STYLES) == m[f"{split}/windows"] == m[f"{split}/support"]
    assert {f"test/f1_{s}" for s in STYLES} <= set(m)
    assert m["n_balls"] >= 4 * 4  # at least min_balls_per_class per style


def test_the_run_logs_the_model_reports_and_plots(chain):
    tmp, _, result = chain
    client = client_for(tmp)
    job = chain_job(tmp)
    names = {f.path for d in ("discriminator", "report", "plots") for f in client.list_artifacts(job.info.run_id, d)}
    assert names >= {"discriminator/model.skops", "discriminator/meta.json", "report/test.json", "report/report.md",
                     "plots/confusion_matrix_test.png", "plots/tsne_test.png", "plots/balls.png"}
    test = json.loads((result["folder"].parent / "report" / "test.json").read_text())
    assert np.array(test["confusion_matrix"]).sum() == test["macro avg"]["support"]


def test_the_saved_discriminator_reproduces_the_test_predictions(chain):
    tmp, cfg, result = chain
    model = StyleDiscriminator.load(result["folder"], env="hopper", styles=STYLES)
    X, y, _ = discriminator.split_features(cfg, collect.ensure(cfg))
    accuracy = float((model.estimator.predict(X["test"]) == y["test"]).mean())
    assert accuracy == pytest.approx(result["reports"]["test"]["accuracy"])
    z = model.estimator.transform(X["test"])
    assert np.allclose(z.sum(axis=1), 1) and (z >= 0).all()


def test_a_discriminator_of_other_styles_or_env_is_refused(chain):
    _, _, result = chain
    with pytest.raises(StyleshotError, match="trained on the styles .* not on this env's styles"):
        StyleDiscriminator.load(result["folder"], styles=["speed", "energy", "posture", "smooth"])
    with pytest.raises(StyleshotError, match="trained on env=hopper, not env=overcooked"):
        StyleDiscriminator.load(result["folder"], env="overcooked")
    with pytest.raises(StyleshotError, match="is not a saved style discriminator"):
        StyleDiscriminator.load(result["folder"].parent / "nowhere")


def truncated_copy(path: Path, into: Path) -> Path:
    """A copy of `path` in `into` cut to half its bytes (a killed download or copy)."""
    data = path.read_bytes()
    (into / path.name).write_bytes(data[:len(data) // 2])
    return into / path.name


def test_truncated_files_get_one_sentence_naming_them(chain, tmp_path):
    """The chain's own discriminator, base checkpoint and dataset, each cut to half its bytes."""
    import shutil

    from styleshot.algos.checkpoint import load_checkpoint
    from styleshot.stages import pretrain

    tmp, cfg, result = chain
    folder = tmp_path / "disc"
    shutil.copytree(result["folder"], folder)
    truncated_copy(folder / "model.skops", folder)
    with pytest.raises(StyleshotError, match=f"The style discriminator in {folder} is truncated, corrupt"):
        StyleDiscriminator.load(folder)
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp)
        mp.setenv("STYLESHOT_LAUNCH_DIR", str(tmp))
        checkpoint, dataset = pretrain.ensure(cfg, "checkpoint.pt"), collect.ensure(cfg)
    cut = truncated_copy(Path(checkpoint), tmp_path)
    with pytest.raises(StyleshotError, match=f"Checkpoint '{cut}' could not be read .*: it is truncated, corrupt"):
        load_checkpoint(cut, "sac")
    cut = truncated_copy(Path(dataset), tmp_path)
    with pytest.raises(StyleshotError, match=f"trajectory file {cut} is truncated or corrupt"):
        read_dataset(cut)


@pytest.mark.long
def test_another_discriminator_reuses_the_dataset_and_a_foreign_file_is_refused(chain, tmp_path):
    tmp, cfg, _ = chain
    client = client_for(tmp)
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp)
        mp.setenv("STYLESHOT_LAUNCH_DIR", str(tmp))
        dispatch(compose_cfg(["stage=discriminator", "discriminator=kmeans_rf", *SMOKE, *store_overrides(tmp)]))
    stages = runs_by_stage(client)
    assert any(r.data.params.get("discriminator.name") == "kmeans_rf" for r in stages["discriminator"])
    assert len(stages["collect"]) == 1 and len(stages["experts"]) == 4
    # A copy of the dataset relabelled as another env cannot feed a Hopper discriminator.
    foreign = tmp_path / "foreign.h5"
    foreign.write_bytes(Path(collect.ensure(cfg)).read_bytes())
    with h5py.File(foreign, "r+") as f:
        f.attrs["env"] = "overcooked"
    with pytest.raises(StyleshotError, match="holds overcooked trajectories, not hopper"):
        discriminator.split_features(cfg, foreign)


@pytest.mark.long
def test_a_discriminator_sweep_reports_table1_beside_the_paper(chain):
    import statistics

    tmp, _, _ = chain
    sweep = run_cli(["stage=discriminator", *SMOKE, "-m", "discriminator=granular_ball,random_forest", "seed=56,73"], cwd=tmp)
    assert sweep.returncode == 0, sweep.stderr[-2000:]
    out = run_cli([], cwd=tmp, module="styleshot.report")
    assert out.returncode == 0, out.stderr
    text = out.stdout
    # One section per estimator over both seeds (the fit seed is the job seed, not a group).
    assert "### Table 1, discriminator.name=granular_ball (test windows, seeds 56,73, 2 runs" in text
    assert "### Table 1, discriminator.name=random_forest (test windows, seeds 56,73, 2 runs" in text
    client = client_for(tmp)
    gbs = [r for r in runs_by_stage(client)["discriminator"] if r.data.params.get("discriminator.name") == "granular_ball"
           and r.data.params.get("seed") in ("56", "73")]
    precision = [r.data.metrics["test/precision_smooth"] for r in gbs]
    row = next(l for l in text.split("### Table 1, discriminator.name=granular_ball")[1].splitlines()
               if l.startswith("| 0 (smooth)"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert len(gbs) == 2 and cells[1] == f"{statistics.mean(precision):.4g} ± {statistics.stdev(precision):.2g}"
    assert cells[4] == str(int(gbs[0].data.metrics["test/support_smooth"]))
    assert cells[5:] == ["0.98", "0.97", "0.98", "10000"]  # the paper's row for label 0
    assert len(runs_by_stage(client)["experts"]) == 4  # the sweep reused the chain
