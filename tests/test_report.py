"""The report's statistics (Student-t intervals, sample std) and its tables on a real MLflow store."""

from __future__ import annotations

import csv
import math
import statistics

import numpy as np
import pandas as pd
import pytest
from scipy import stats as scipy_stats

from styleshot import report
from styleshot.stats import paired_t_interval, t_interval


def cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def table_rows(text: str, heading: str) -> dict[str, list[str]]:
    """The rows (as cells, keyed by their first cell) of the markdown table under `heading`."""
    section = text.split(heading)[1].split("###")[0]
    lines = [line for line in section.splitlines() if line.startswith("|")]
    header, rows = cells(lines[0]), [cells(line) for line in lines[2:]]
    return {row[0]: dict(zip(header, row)) for row in rows}


@pytest.mark.parametrize("values", [[1.0, 2.0, 3.0, 4.0], [0.81, 0.78, 0.86]])
@pytest.mark.parametrize("confidence", [0.95, 0.9])
def test_the_t_interval_is_scipys_student_t_with_n_minus_1_dof(values, confidence):
    mean, low, high, n = t_interval(values, confidence)
    expected = scipy_stats.t.interval(confidence, len(values) - 1, loc=np.mean(values), scale=scipy_stats.sem(values))
    assert n == len(values) and mean == pytest.approx(np.mean(values))
    assert (low, high) == pytest.approx(expected)


def test_the_t_interval_of_one_to_four_matches_the_t_table():
    _, low, high, _ = t_interval([1, 2, 3, 4])
    half = 3.182 * statistics.stdev([1, 2, 3, 4]) / 2  # t_{0.975, 3 dof} = 3.182 in any t table
    assert (low, high) == pytest.approx((2.5 - half, 2.5 + half), abs=1e-3)


def test_one_value_has_no_interval_and_nans_are_dropped():
    mean, low, high, n = t_interval([5.0])
    assert (mean, n) == (5.0, 1) and math.isnan(low) and math.isnan(high)
    assert t_interval([1.0, float("nan"), 3.0]) == t_interval([1.0, 3.0])
    assert t_interval([])[3] == 0 and math.isnan(t_interval([])[0])


def test_the_paired_interval_is_the_interval_of_the_differences():
    a, b = [0.80, 0.85, 0.95, 0.70], [0.50, 0.60, 0.55, 0.52]
    diffs = np.subtract(a, b)
    assert paired_t_interval(a, b) == pytest.approx(t_interval(diffs))
    ci = scipy_stats.ttest_rel(a, b).confidence_interval(0.95)
    assert paired_t_interval(a, b)[1:3] == pytest.approx((ci.low, ci.high))
    assert paired_t_interval(a, b)[1:3] != pytest.approx(t_interval(a)[1:3])  # not an interval of a alone


def test_aggregate_groups_by_the_varying_params_and_uses_the_sample_std():
    returns = {"smooth": [10.0, 12.0, 17.0], "speed": [3.0, 3.5, 5.5]}
    frame = pd.DataFrame([{"run_id": f"{style}{seed}", "status": "FINISHED", "params.seed": seed,
                           "params.style.name": style, "params.env.name": "hopper", "metrics.eval/return": value}
                          for style, values in returns.items() for seed, value in zip(["42", "56", "73"], values)])
    by = report.varying(frame)
    assert by == ["style.name"]  # neither the seed nor the constant env
    table = report.aggregate(frame, by, ["eval/return"])
    assert list(table["style.name"]) == ["smooth", "speed"] and list(table["n"]) == [3, 3]
    assert list(table["seeds"]) == ["42,56,73"] * 2
    for (_, row), values in zip(table.iterrows(), returns.values()):
        assert row["eval/return mean"] == pytest.approx(np.mean(values))
        assert row["eval/return std"] == pytest.approx(np.std(values, ddof=1))
        assert row["eval/return std"] != pytest.approx(np.std(values, ddof=0))
        assert (row["eval/return low"], row["eval/return high"]) == pytest.approx(
            scipy_stats.t.interval(0.95, 2, loc=np.mean(values), scale=scipy_stats.sem(values)))


def test_aggregate_of_one_run_has_zero_std_and_no_interval_and_counts_missing_metrics():
    frame = pd.DataFrame([{"status": "FINISHED", "params.seed": "42", "metrics.a": 1.0, "metrics.b": 2.0},
                          {"status": "FAILED", "params.seed": "56", "metrics.a": 3.0, "metrics.b": float("nan")}])
    (row,) = [r for _, r in report.aggregate(frame, [], ["a", "b", "absent"]).iterrows()]
    assert (row["n"], row["finished"], row["a n"], row["b n"], row["absent n"]) == (2, 1, 2, 1, 0)
    assert row["b std"] == 0 and math.isnan(row["b low"]) and math.isnan(row["b high"])
    assert report.cell(row, "b") == "2 ± 0 (n=1)" and report.cell(row, "absent") == "–"


def log_runs(client, exp, parent, params: dict, metrics: dict, stage: str = "finetune"):
    run = client.create_run(exp, tags={"mlflow.parentRunId": parent.info.run_id, "styleshot.stage": stage})
    for name, value in params.items():
        client.log_param(run.info.run_id, name, value)
    for name, value in metrics.items():
        client.log_metric(run.info.run_id, name, value)
    client.set_terminated(run.info.run_id)


def test_a_fine_tune_sweep_reports_means_sample_stds_and_the_paired_t_interval(tmp_path):
    from mlflow.tracking import MlflowClient

    uri = f"sqlite:///{tmp_path}/mlflow.db"
    client = MlflowClient(tracking_uri=uri)
    exp = client.create_experiment("t", artifact_location=str(tmp_path / "artifacts"))
    parent = client.create_run(exp, tags={"styleshot.sweep": "true"})
    seeds = ["42", "56", "73"]
    data = {"mix_0011": {"eval/return": [100.0, 110.0, 130.0], "eval/base/return": [90.0, 95.0, 97.0],
                         "eval/style_cos": [0.80, 0.85, 0.95], "eval/base/style_cos": [0.50, 0.60, 0.55]},
            "mix_0110": {"eval/return": [50.0, 70.0], "eval/base/return": [60.0, 61.0],  # a seed short
                         "eval/style_cos": [0.6, 0.7], "eval/base/style_cos": [0.5, 0.4]},
            "speed": {"eval/return": [80.0], "eval/base/return": [70.0], "eval/style_cos": [0.9], "eval/base/style_cos": [0.3]}}
    for style, metrics in data.items():
        for k, seed in enumerate(seeds[:len(metrics["eval/return"])]):
            log_runs(client, exp, parent, {"env.name": "hopper", "seed": seed, "style.name": style},
                     {name: values[k] for name, values in metrics.items()})
    client.set_terminated(parent.info.run_id)
    out = tmp_path / "results" / "finetune.md"
    assert report.main([f"tracking.uri={uri}", f"sweep={parent.info.run_id}", "--out", str(out)]) == 0
    text = out.read_text()
    assert ", 6 runs, mean ± std over seeds" in text.splitlines()[0]

    finetune = table_rows(text, "### Fine-tunes beside the Original-RL control")
    assert list(finetune) == ["mix_0011", "mix_0110", "speed"]
    for style, metrics in data.items():
        row, values = finetune[style], metrics["eval/return"]
        std = statistics.stdev(values) if len(values) > 1 else 0.0
        assert row["n"] == str(len(values)) and row["seeds"] == ",".join(seeds[:len(values)])
        assert row["return"] == f"{statistics.fmean(values):.4g} ± {std:.2g}"
    gains = np.subtract(data["mix_0011"]["eval/style_cos"], data["mix_0011"]["eval/base/style_cos"])
    low, high = scipy_stats.t.interval(0.95, 2, loc=gains.mean(), scale=scipy_stats.sem(gains))
    assert finetune["mix_0011"]["cos gain [95% t-CI]"] == f"{gains.mean():+.3f} [{low:+.3f}, {high:+.3f}] (n=3)"
    assert finetune["speed"]["cos gain [95% t-CI]"] == "+0.600 [–, –] (n=1)"
    assert (finetune["mix_0011"]["paper cos"], finetune["mix_0011"]["paper MSE"]) == ("0.9113", "0.2244")
    assert finetune["speed"]["paper return"] == "1053.02 ± 78.33"

    sweep = table_rows(text, text.splitlines()[0])
    assert sweep["mix_0011"]["finished"] == "3/3"
    assert sweep["mix_0011"]["eval/return"] == f"{statistics.fmean([100, 110, 130]):.4g} ± {statistics.stdev([100, 110, 130]):.2g}"

    with open(out.with_suffix(".csv"), newline="") as handle:
        rows = {row["style.name"]: row for row in csv.DictReader(handle)}
    returns = data["mix_0011"]["eval/return"]
    low, high = scipy_stats.t.interval(0.95, 2, loc=np.mean(returns), scale=scipy_stats.sem(returns))
    row = rows["mix_0011"]
    assert (row["n"], row["seeds"], row["eval/return n"]) == ("3", "42,56,73", "3")
    assert float(row["eval/return mean"]) == pytest.approx(np.mean(returns))
    assert float(row["eval/return std"]) == pytest.approx(statistics.stdev(returns))
    assert (float(row["eval/return low"]), float(row["eval/return high"])) == pytest.approx((low, high))
    assert rows["speed"]["eval/return low"] == ""  # n = 1: no interval
    assert (tmp_path / "results" / "finetune_returns.png").stat().st_size > 5_000
    assert [f.path for f in client.list_artifacts(parent.info.run_id, "report")] == ["report/returns.png"]


def test_overcooked_table3_reports_the_sample_std_over_seeds(tmp_path):
    from mlflow.tracking import MlflowClient

    uri = f"sqlite:///{tmp_path}/mlflow.db"
    client = MlflowClient(tracking_uri=uri)
    exp = client.create_experiment("t", artifact_location=str(tmp_path / "artifacts"))
    parent = client.create_run(exp, tags={"styleshot.sweep": "true"})
    returns = {"0.2": [150.0, 170.0, 200.0], "1.0": [120.0, 125.0, 160.0]}
    for weight, values in returns.items():
        for seed, value in zip(["42", "56", "73"], values):
            log_runs(client, exp, parent, {"env.name": "overcooked", "seed": seed, "style.name": "enjoyable",
                                           "schedule.w": weight},
                     {"eval/return": value, "eval/top1_accuracy": 0.5, "eval/style_vector_enjoyable": 0.7})
    client.set_terminated(parent.info.run_id)
    out = tmp_path / "team.md"
    assert report.main([f"tracking.uri={uri}", f"sweep={parent.info.run_id}", "--out", str(out)]) == 0
    table3 = table_rows(out.read_text(), "### Table 3 (Overcooked, constant style weight)")
    assert list(table3) == ["0.2", "1.0"]
    for weight, values in returns.items():
        assert table3[weight]["n"] == "3" and table3[weight]["avg reward"] == f"{statistics.fmean(values):.1f}"
        assert table3[weight]["std"] == f"{statistics.stdev(values):.2f}" != f"{statistics.pstdev(values):.2f}"
    assert table3["0.2"]["paper avg reward"] == "191.5"


def test_a_missing_cell_reads_a_dash_even_in_a_numeric_column():
    """A paper value the paper does not give (None beside numbers: pandas makes it NaN) is "–", never "nan"."""
    table = report.markdown(["mix", "paper cos"], [["mix_1100", None], ["mix_1010", 0.6563]])
    cells = {row[0]: row[1] for row in ([c.strip() for c in line.strip("|").split("|")] for line in table.splitlines()[2:])}
    assert cells == {"mix_1100": "–", "mix_1010": "0.6563"}


def test_fig4_sets_bc_and_original_rl_beside_the_fine_tune_with_paired_gains_across_two_sweeps(tmp_path):
    """A fine-tune sweep and a BC sweep, joined by `sweep=ID,ID`: per style, each method's mean ± std, and the
    fine-tune's gains over BC and over the base as the t-interval of the per-seed differences."""
    from mlflow.tracking import MlflowClient

    uri = f"sqlite:///{tmp_path}/mlflow.db"
    client = MlflowClient(tracking_uri=uri)
    exp = client.create_experiment("t", artifact_location=str(tmp_path / "artifacts"))
    ft_parent, bc_parent = (client.create_run(exp, tags={"styleshot.sweep": "true"}) for _ in range(2))
    seeds = ["42", "56", "73"]
    ft = {"eval/style_cos": [0.70, 0.75, 0.72], "eval/base/style_cos": [0.50, 0.55, 0.40],
          "eval/return": [3000.0, 3100.0, 2900.0], "eval/base/return": [1200.0, 1500.0, 1300.0]}
    bc = {"eval/style_cos": [0.95, 0.97, 0.99], "eval/return": [2000.0, 2500.0, 2100.0]}
    for k, seed in enumerate(seeds):
        params = {"env.name": "hopper", "seed": seed, "style.name": "smooth"}
        log_runs(client, exp, ft_parent, params, {m: v[k] for m, v in ft.items()})
        log_runs(client, exp, bc_parent, params | {"baseline.name": "bc"}, {m: v[k] for m, v in bc.items()}, "baseline")
    for parent in (ft_parent, bc_parent):
        client.set_terminated(parent.info.run_id)
    out = tmp_path / "fig4.md"
    assert report.main([f"tracking.uri={uri}", f"sweep={ft_parent.info.run_id},{bc_parent.info.run_id}", "--out", str(out)]) == 0
    section = out.read_text().split("### Fig. 4")[1]
    rows = {tuple(c[:2]): c for c in (cells(line) for line in section.splitlines() if line.startswith("| smooth"))}
    assert rows["smooth", "BC"][3] == f"{statistics.fmean(bc['eval/return']):.4g} ± {statistics.stdev(bc['eval/return']):.2g}"
    assert rows["smooth", "Original RL"][5] == f"{statistics.fmean(ft['eval/base/style_cos']):.4g} ± " \
                                               f"{statistics.stdev(ft['eval/base/style_cos']):.2g}"
    assert rows["smooth", "Fine-tune RL"][-1] == "1248.3 ± 431.85"
    for rival, key in (("BC", "eval/style_cos"), ("Original RL", "eval/base/style_cos")):
        rival_values = bc[key] if rival == "BC" else ft[key]
        mean, low, high, n = paired_t_interval(ft["eval/style_cos"], rival_values)
        assert rows["smooth", f"Fine-tune RL − {rival}"][2] == f"{mean:+.4g} [{low:+.4g}, {high:+.4g}] (n=3)"
    assert low > 0 and paired_t_interval(ft["eval/style_cos"], bc["eval/style_cos"])[2] < 0  # above the base, below BC
    assert {f.path for f in client.list_artifacts(ft_parent.info.run_id, "report")} == {"report/returns.png", "report/cos.png"}
    assert (tmp_path / "fig4_cos.png").stat().st_size > 5_000


def test_fig7s_interpolated_vectors_are_rows_beside_the_papers_returns(tmp_path):
    from mlflow.tracking import MlflowClient

    uri = f"sqlite:///{tmp_path}/mlflow.db"
    client = MlflowClient(tracking_uri=uri)
    exp = client.create_experiment("t", artifact_location=str(tmp_path / "artifacts"))
    parent = client.create_run(exp, tags={"styleshot.sweep": "true"})
    for vector in ([0.2, 0.3, 0.8, 0.3], [0.2, 0.4, 0.5, 0.6]):
        for seed in ("42", "56"):
            log_runs(client, exp, parent, {"env.name": "hopper", "seed": seed, "style.name": "vector", "style.vector": vector},
                     {"eval/return": 3000.0, "eval/base/return": 1300.0, "eval/style_cos": 0.8, "eval/base/style_cos": 0.6})
    client.set_terminated(parent.info.run_id)
    out = tmp_path / "fig7.md"
    assert report.main([f"tracking.uri={uri}", f"sweep={parent.info.run_id}", "--out", str(out)]) == 0
    finetune = table_rows(out.read_text(), "### Fine-tunes beside the Original-RL control")
    assert finetune["[0.2, 0.3, 0.8, 0.3]"]["paper return"] == "3237 ± –"
    assert finetune["[0.2, 0.4, 0.5, 0.6]"]["paper return"] == "3222 ± –"


def test_one_shot_rows_are_one_per_demo_file(tmp_path):
    """`oneshot_baselines`: every run's style.name is "demo"; the Fig. 4 table keeps a row per demo file."""
    from mlflow.tracking import MlflowClient

    uri = f"sqlite:///{tmp_path}/mlflow.db"
    client = MlflowClient(tracking_uri=uri)
    exp = client.create_experiment("t", artifact_location=str(tmp_path / "artifacts"))
    parent = client.create_run(exp, tags={"styleshot.sweep": "true"})
    cos = {("demos/smooth.h5", "finetune"): 0.3, ("demos/smooth.h5", "baseline"): 0.9,
           ("demos/energy.h5", "finetune"): 0.6, ("demos/energy.h5", "baseline"): 0.5}
    for (demo, stage), value in cos.items():
        for seed in ("42", "56"):
            log_runs(client, exp, parent, {"env.name": "hopper", "seed": seed, "style.name": "demo", "style.demo": demo,
                                           "stage": stage},
                     {"eval/return": 3000.0, "eval/base/return": 1300.0, "eval/style_cos": value + int(seed) / 1000,
                      "eval/base/style_cos": 0.2}, stage)
    client.set_terminated(parent.info.run_id)
    out = tmp_path / "oneshot.md"
    assert report.main([f"tracking.uri={uri}", f"sweep={parent.info.run_id}", "--out", str(out)]) == 0
    section = out.read_text().split("### Fig. 4")[1]
    rows = {tuple(c[:2]): c for c in (cells(line) for line in section.splitlines() if ".h5 demo" in line)}
    assert {target for target, _ in rows} == {"smooth.h5 demo", "energy.h5 demo"}
    assert rows["smooth.h5 demo", "BC"][5].startswith("0.949 ± ")
    assert rows["energy.h5 demo", "Fine-tune RL − BC"][2].startswith("+0.1 [")  # paired on seed: exactly +0.1


def test_table2_sets_the_multitask_policy_beside_the_fine_tune_with_wins_and_the_papers_columns(tmp_path):
    """Fine-tunes and zero-shot multi-task grades per target: per target the seed means and who wins (cos higher,
    MSE lower), the paper's Table 2 row and its wins; over the targets the t-interval and the share of wins."""
    from mlflow.tracking import MlflowClient

    uri = f"sqlite:///{tmp_path}/mlflow.db"
    client = MlflowClient(tracking_uri=uri)
    exp = client.create_experiment("t", artifact_location=str(tmp_path / "artifacts"))
    parent = client.create_run(exp, tags={"styleshot.sweep": "true"})
    # (fine-tune cos, multi cos) per target; MSE = 1 − cos here, so the MSE wins follow the cos wins
    cos = {"mix_0011": (0.9, 0.6), "mix_0110": (0.4, 0.7), "mix_1010": (0.8, 0.5)}
    for style, (ft, multi) in cos.items():
        for seed in ("42", "56"):
            shift = int(seed) / 10_000
            common = {"env.name": "hopper", "seed": seed, "style.name": style}
            log_runs(client, exp, parent, common | {"stage": "finetune"},
                     {"eval/return": 3000.0, "eval/base/return": 1300.0, "eval/style_cos": ft + shift,
                      "eval/style_mse": 1 - ft - shift, "eval/base/style_cos": 0.2, "eval/deterministic/style_cos": ft})
            log_runs(client, exp, parent, common | {"stage": "baseline", "baseline.name": "multitask"},
                     {"eval/return": 2900.0, "eval/style_cos": multi + shift, "eval/style_mse": 1 - multi - shift,
                      "eval/deterministic/style_cos": multi}, "baseline")
    client.set_terminated(parent.info.run_id)
    out = tmp_path / "table2.md"
    assert report.main([f"tracking.uri={uri}", f"sweep={parent.info.run_id}", "--out", str(out)]) == 0
    text = out.read_text()
    rows = table_rows(text.split("Over the targets")[0], "### Table 2 / Fig. 6")
    assert set(rows) == set(cos)
    assert rows["mix_0011"]["fine-tune cos"] == f"{0.9 + 0.0049:.3f}" and rows["mix_0011"]["multi cos"] == f"{0.6 + 0.0049:.3f}"
    assert [rows[s]["cos win"] for s in cos] == ["yes", "no", "yes"] == [rows[s]["MSE win"] for s in cos]
    assert (rows["mix_0011"]["paper cos"], rows["mix_0011"]["paper multi cos"]) == ("0.9113", "0.7663")
    assert (rows["mix_0110"]["paper cos win"], rows["mix_0110"]["paper MSE win"]) == ("yes", "yes")
    summary = text.split("Over the targets")[1]
    lines = {c[0]: c for c in (cells(line) for line in summary.splitlines() if line.startswith("|"))}
    assert lines["cos"][5] == "2 of 3 (67 %)" and lines["MSE"][5] == "2 of 3 (67 %)"
    mean, low, high, n = paired_t_interval([0.9049, 0.4049, 0.8049], [0.6049, 0.7049, 0.5049])
    assert lines["cos"][4] == f"{mean:+.4g} [{low:+.4g}, {high:+.4g}]" and n == 3
    assert "Multi-task" in text.split("### Fig. 4")[1]  # the method table has the multi-task rows too
    assert {f.path for f in client.list_artifacts(parent.info.run_id, "report")} >= {"report/scatter.png", "report/cos.png"}
    assert (tmp_path / "table2_scatter.png").stat().st_size > 5_000


def test_the_multitask_summary_takes_both_means_over_the_targets_both_were_graded_on(tmp_path):
    """A fine-tune whose episodes never reach a style window has no cos: it is left out of both means (not of one)
    and named, and counted as no win."""
    from mlflow.tracking import MlflowClient

    uri = f"sqlite:///{tmp_path}/mlflow.db"
    client = MlflowClient(tracking_uri=uri)
    exp = client.create_experiment("t", artifact_location=str(tmp_path / "artifacts"))
    parent = client.create_run(exp, tags={"styleshot.sweep": "true"})
    cos = {"mix_0011": (0.9, 0.6), "mix_0110": (0.5, 0.7), "mix_1010": (None, 0.1)}  # mix_1010's fine-tune fell
    for style, (ft, multi) in cos.items():
        common = {"env.name": "hopper", "seed": "42", "style.name": style}
        graded = {} if ft is None else {"eval/style_cos": ft, "eval/style_mse": 1 - ft, "eval/deterministic/style_cos": ft}
        log_runs(client, exp, parent, common | {"stage": "finetune"},
                 {"eval/return": 10.0 if ft is None else 3000.0, "eval/base/return": 1300.0, "eval/base/style_cos": 0.2} | graded)
        log_runs(client, exp, parent, common | {"stage": "baseline", "baseline.name": "multitask"},
                 {"eval/return": 2900.0, "eval/style_cos": multi, "eval/style_mse": 1 - multi,
                  "eval/deterministic/style_cos": multi}, "baseline")
    client.set_terminated(parent.info.run_id)
    out = tmp_path / "fig6.md"
    assert report.main([f"tracking.uri={uri}", f"sweep={parent.info.run_id}", "--out", str(out)]) == 0
    summary = out.read_text().split("Over the targets")[1]
    lines = {c[0]: c for c in (cells(line) for line in summary.splitlines() if line.startswith("|"))}
    mean, low, high, n = t_interval([0.6, 0.7])  # the multi-task policy on the two graded targets, not on three
    assert lines["cos"][1] == "2" and lines["cos"][3] == f"{mean:.4g} [{low:.4g}, {high:.4g}]"
    assert lines["cos"][5] == "1 of 3 (33 %)"
    assert "counted as no win: mix_1010." in summary


def test_the_behaviour_table_names_every_hopper_statistic():
    """The report reads the statistics by name without importing the env: its list is the env's."""
    from styleshot.envs.hopper import LOWER_IS_MORE
    from styleshot.report import BEHAVIOUR

    assert BEHAVIOUR == tuple(LOWER_IS_MORE)


@pytest.mark.parametrize("args, message", [
    (["tracking.uri=bogus://x"], "error: tracking.uri 'bogus://x' cannot be opened"),
    (["--out", "{blocker}/table.md"], "error: --out {blocker}/table.md cannot be written: {blocker} is a file, not a folder."),
])
def test_a_store_that_cannot_be_opened_or_an_out_that_cannot_be_written_is_one_sentence(tmp_path, capsys, args, message):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    args = [a.format(blocker=blocker) for a in args]
    assert report.main([f"tracking.uri=sqlite:///{tmp_path}/mlruns/mlflow.db", *args]) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(message.format(blocker=blocker)), lines


def test_the_methods_table_sets_each_method_beside_the_control_paired_on_seed_and_draws_the_trade_off(tmp_path):
    """Two seeds of the α = 0 control, the paper's form and the anchored method toward smooth: one row per method
    (return ÷ base, cos, the share with smooth on top, in both views), each method's paired gains over the control
    and the paper's form as Student-t intervals (n = 2), and the cos-against-return scatter logged to the sweep."""
    from mlflow.tracking import MlflowClient

    uri = f"sqlite:///{tmp_path}/mlflow.db"
    client = MlflowClient(tracking_uri=uri)
    exp = client.create_experiment("t", artifact_location=str(tmp_path / "artifacts"))
    parent = client.create_run(exp, tags={"styleshot.sweep": "true"})
    styles = ["smooth", "energy", "posture", "speed"]
    runs = {("paper", "0.0"): ([0.20, 0.30], [1000.0, 1010.0], [0.1, 0.9]),  # (cos, return, ẑ smooth) per seed
            ("paper", "0.4"): ([0.25, 0.30], [990.0, 1000.0], [0.1, 0.2]),
            ("anchored", "0.4"): ([0.90, 0.99], [950.0, 900.0], [0.9, 0.8])}
    for (method, alpha), (cos, returns, smooth) in runs.items():
        for k, seed in enumerate(["42", "56"]):
            vector = {f"{view}/style_vector_{s}": (smooth[k] if s == "smooth" else 0.5) for s in styles
                      for view in ("eval", "eval/deterministic")}
            log_runs(client, exp, parent, {"env.name": "hopper", "env.styles": str(styles), "seed": seed,
                                           "style.name": "smooth", "finetune.method.name": method, "reward.alpha": alpha},
                     {"eval/return": returns[k], "eval/base/return": 1000.0, "eval/deterministic/return": returns[k] / 2,
                      "eval/base/deterministic/return": 1000.0, "eval/style_cos": cos[k], "eval/deterministic/style_cos": cos[k],
                      "eval/base/style_cos": 0.2, **{f"target/{s}": float(s == "smooth") for s in styles}, **vector})
    client.set_terminated(parent.info.run_id)
    out = tmp_path / "methods.md"
    assert report.main([f"tracking.uri={uri}", f"sweep={parent.info.run_id}", "--out", str(out)]) == 0
    section = out.read_text().split("### The fine-tune methods")[1].split("###")[0]
    lines = [cells(line) for line in section.splitlines() if line.startswith("| smooth")]
    rows = {line[1]: line for line in lines if "−" not in line[1]}
    assert list(rows) == ["α = 0 control", "paper", "anchored"]
    assert rows["anchored"][2:9] == ["2", "0.925 ± 0.035", "0.4625 ± 0.018", "0.945 ± 0.064", "0.945 ± 0.064", "1 ± 0", "1 ± 0"]
    assert rows["α = 0 control"][7:9] == ["0.5 ± 0.71", "0.5 ± 0.71"]  # smooth on top at one seed of two
    gains = {line[1]: line for line in lines if "−" in line[1]}
    assert list(gains) == ["paper − α = 0 control", "anchored − α = 0 control", "anchored − paper"]
    diffs = np.subtract([0.90, 0.99], [0.20, 0.30])
    low, high = scipy_stats.t.interval(0.95, 1, loc=diffs.mean(), scale=scipy_stats.sem(diffs))
    assert gains["anchored − α = 0 control"][2] == f"{diffs.mean():+.3f} [{low:+.3f}, {high:+.3f}] (n=2)"
    assert gains["anchored − paper"][4].startswith("-0.070 [")  # (0.95 − 0.99 + 0.90 − 1.00) / 2
    assert (tmp_path / "methods_methods.png").stat().st_size > 5_000
    assert "report/methods.png" in [f.path for f in client.list_artifacts(parent.info.run_id, "report")]
