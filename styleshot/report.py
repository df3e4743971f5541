"""MLflow runs → tables: `python -m styleshot.report sweep=last [tracking.uri=URI] [--out PATH.md]`.

`sweep=ID1,ID2` merges several sweeps into one table (seeds added by a later sweep, for instance).

A sweep's children are grouped by the params that vary across them (the seed excluded), and each
final metric is shown as mean ± std over the seeds of a group. A sweep of `stage=discriminator`
jobs (`experiment=table1_discriminator`) also gets the paper's Table 1 layout per group: per-style
test precision, recall, F1 and support, accuracy, macro and weighted averages, beside the paper's
numbers (its labels 0-3 are the env's styles in order). `--out` writes the markdown and a CSV
beside it (small files to commit under experiments/results/).
"""

from __future__ import annotations

import argparse
import csv
import os
import statistics
import sys
from pathlib import Path

from styleshot import StyleshotError

SEED_PARAMS = ("seed", "pipeline.seed")
DEFAULT_METRICS = ("eval/return", "eval/return_std", "train/episode_return", "eval/style_cos", "eval/style_mse",
                   "test/accuracy", "test/macro_f1", "test/weighted_f1", "test/log_loss", "val/macro_f1", "fit_seconds")


def default_uri() -> str:
    return f"sqlite:///{os.path.abspath('mlruns/mlflow.db')}"


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m styleshot.report", description=__doc__.splitlines()[0])
    parser.add_argument("items", nargs="*", help="sweep=last|RUN_ID[,RUN_ID...]  tracking.uri=URI  metrics=a,b")
    parser.add_argument("--out", help="write the markdown table here and a CSV beside it")
    args = parser.parse_args(argv)
    opts = {"sweep": "last", "tracking.uri": default_uri(), "metrics": None}
    for item in args.items:
        key, sep, value = item.partition("=")
        if not sep or key not in opts:
            raise StyleshotError(f"Unknown report argument '{item}': expected sweep=last|ID, tracking.uri=URI or metrics=a,b.")
        opts[key] = value
    args.opts = opts
    return args


def find_sweep(client, sweep: str):
    if sweep != "last":
        try:
            return client.get_run(sweep)
        except Exception:  # noqa: BLE001
            raise StyleshotError(f"No run with id '{sweep}' in this store: pass sweep=last or a sweep's run id.") from None
    exps = [e.experiment_id for e in client.search_experiments()]
    runs = client.search_runs(exps, filter_string="tags.`styleshot.sweep` = 'true'",
                              order_by=["attributes.start_time DESC"], max_results=1) if exps else []
    if not runs:
        raise StyleshotError("No sweep in this store yet: run one with `python -m styleshot.run ... -m seed=42,56,73`.")
    return runs[0]


def children_of(client, parent):
    exps = [e.experiment_id for e in client.search_experiments()]
    runs = client.search_runs(exps, filter_string=f"tags.`mlflow.parentRunId` = '{parent.info.run_id}'")
    return sorted(runs, key=lambda r: r.info.start_time)


def fmt(values: list[float]) -> str:
    if not values:
        return "–"
    mean = statistics.fmean(values)
    std = statistics.stdev(values) if len(values) > 1 else 0.0
    return f"{mean:.4g} ± {std:.2g}"


def varying_params(children) -> list[str]:
    """The params (the seeds excluded) whose values differ across `children`, sorted."""
    keys = sorted({k for r in children for k in r.data.params})
    return [k for k in keys if k not in SEED_PARAMS and len({r.data.params.get(k) for r in children}) > 1]


def sweep_table(children, metrics: list[str] | None = None) -> tuple[list[str], list[list], list[dict]]:
    """(header, markdown rows, csv rows) of children grouped by their varying non-seed params."""
    varying = varying_params(children)
    if metrics is None:
        present = {k for r in children for k in r.data.metrics}
        metrics = [m for m in DEFAULT_METRICS if m in present] + sorted(
            m for m in present if m.startswith("eval/") and m.count("/") == 1 and m not in DEFAULT_METRICS)
    groups: dict[tuple, list] = {}
    for r in children:
        groups.setdefault(tuple(r.data.params.get(k) for k in varying), []).append(r)
    header = varying + ["seeds", "finished"] + metrics
    rows, csv_rows = [], []
    for values, runs in groups.items():
        seeds = ",".join(sorted({r.data.params.get("seed", "?") for r in runs}, key=str))
        finished = sum(r.info.status == "FINISHED" for r in runs)
        cells = [fmt([r.data.metrics[m] for r in runs if m in r.data.metrics]) for m in metrics]
        rows.append(list(values) + [seeds, f"{finished}/{len(runs)}"] + cells)
        row = dict(zip(varying, values), seeds=seeds, finished=finished, n=len(runs))
        for m in metrics:
            vals = [r.data.metrics[m] for r in runs if m in r.data.metrics]
            row[f"{m} mean"] = statistics.fmean(vals) if vals else ""
            row[f"{m} std"] = (statistics.stdev(vals) if len(vals) > 1 else 0.0) if vals else ""
        csv_rows.append(row)
    return header, rows, csv_rows


PAPER_TABLES = Path(__file__).resolve().parents[1] / "experiments" / "paper_tables.yaml"


def paper(table: str) -> dict:
    """The paper's rows of `table` (experiments/paper_tables.yaml), keyed as strings."""
    import yaml

    data = yaml.safe_load(PAPER_TABLES.read_text()) if PAPER_TABLES.exists() else {}
    return {str(k): v for k, v in (data.get(table) or {}).items()}


def paired_bootstrap_ci(diffs: list[float], n: int = 10_000, seed: int = 0) -> tuple[float, float]:
    """95% percentile-bootstrap CI of the mean of paired differences (resampling seeds)."""
    import numpy as np

    d = np.asarray(diffs, dtype=float)
    means = np.random.default_rng(seed).choice(d, size=(n, len(d)), replace=True).mean(axis=1)
    return float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def fmt_count(values: list[float]) -> str:
    """A support count: the number when every seed has the same, else mean ± std."""
    return str(int(values[0])) if values and len(set(values)) == 1 else fmt(values)


def table1(children, split: str = "test") -> str:
    """Table 1 per group of discriminator runs (mean ± std over seeds), beside the paper's rows."""
    varying = varying_params(children)
    groups: dict[tuple, list] = {}
    for r in children:
        if r.info.status == "FINISHED":
            groups.setdefault(tuple(r.data.params.get(k) for k in varying), []).append(r)
    out = []
    for values, runs in groups.items():
        styles = [m.removeprefix(f"{split}/f1_") for m in sorted(runs[0].data.metrics, key=str)
                  if m.startswith(f"{split}/f1_")]
        styles = sorted(styles, key=lambda s: runs[0].data.params.get("env.styles", "").find(s))
        seeds = ",".join(sorted({r.data.params.get("seed", "?") for r in runs}, key=str))
        name = ", ".join(f"{k}={v}" for k, v in zip(varying, values)) or "all runs"
        get = lambda m: [r.data.metrics[m] for r in runs if m in r.data.metrics]  # noqa: E731
        header = ["label", "precision", "recall", "F1", "support", "paper P", "paper R", "paper F1", "paper support"]
        rows, table = [], paper("table1")
        for k, style in enumerate(styles):
            paper_row = table.get(str(k), [None] * 4)
            rows.append([f"{k} ({style})", fmt(get(f"{split}/precision_{style}")), fmt(get(f"{split}/recall_{style}")),
                         fmt(get(f"{split}/f1_{style}")), fmt_count(get(f"{split}/support_{style}")), *paper_row])
        rows.append(["accuracy", "", "", fmt(get(f"{split}/accuracy")), fmt_count(get(f"{split}/support")),
                     "", "", *table.get("accuracy", [None] * 4)[2:]])
        for avg, prefix in (("macro avg", "macro"), ("weighted avg", "weighted")):
            rows.append([avg, fmt(get(f"{split}/{prefix}_precision")), fmt(get(f"{split}/{prefix}_recall")),
                         fmt(get(f"{split}/{prefix}_f1")), fmt_count(get(f"{split}/support")), *table.get(avg, [None] * 4)])
        rows = [[("–" if c is None else c) for c in row] for row in rows]
        out.append(f"### Table 1, {name} ({split} windows, seeds {seeds}, {len(runs)} runs; "
                   f"{split} log loss {fmt(get(f'{split}/log_loss'))})\n\n{markdown(header, rows)}\n")
    return "\n".join(out)


def finetune_table(children) -> str:
    """Fine-tunes per group (mean ± std over seeds) beside the Original-RL control (`eval/base/*`,
    the same seed's base policy under the same grader), the gain's paired-bootstrap 95% CI over
    seeds, and the paper's Table 2 / Table 5 numbers where the group is one of their rows."""
    varying = varying_params(children)
    groups: dict[tuple, list] = {}
    for r in children:
        if r.info.status == "FINISHED" and "eval/return" in r.data.metrics:
            groups.setdefault(tuple(r.data.params.get(k) for k in varying), []).append(r)
    t2, t5 = paper("table2"), paper("table5")
    header = [*varying, "seeds", "return", "base return", "style cos", "base cos", "cos gain [95% CI]",
              "style MSE", "top-1/top-2 acc", "paper cos", "paper MSE", "paper return"]
    rows = []
    for values, runs in groups.items():
        get = lambda m: [r.data.metrics[m] for r in runs if m in r.data.metrics]  # noqa: E731
        gains = [r.data.metrics["eval/style_cos"] - r.data.metrics["eval/base/style_cos"] for r in runs
                 if {"eval/style_cos", "eval/base/style_cos"} <= set(r.data.metrics)]
        low, high = paired_bootstrap_ci(gains) if gains else (float("nan"), float("nan"))
        gain = f"{statistics.fmean(gains):+.3f} [{low:+.3f}, {high:+.3f}]" if gains else "–"
        acc = get("eval/top1_accuracy") or get("eval/top2_accuracy")
        name = runs[0].data.params.get("style.name", "")
        p2, p5 = t2.get(name, [None] * 4), t5.get(name, [None] * 2)
        rows.append([*values, ",".join(sorted({r.data.params.get("seed", "?") for r in runs}, key=str)),
                     fmt(get("eval/return")), fmt(get("eval/base/return")), fmt(get("eval/style_cos")),
                     fmt(get("eval/base/style_cos")), gain, fmt(get("eval/style_mse")), fmt(acc),
                     p2[1] if p2[1] is not None else "–", p2[0] if p2[0] is not None else "–",
                     f"{p5[0]} ± {p5[1]}" if p5[0] is not None else "–"])
    return ("### Fine-tunes beside the Original-RL control (evaluation discriminator)\n\n"
            + markdown(header, rows) + "\n")


def team_tables(children) -> str:
    """Overcooked fine-tunes in the layout of the paper's Table 3 (per constant style weight) and
    Table 4 (per learning rate), beside its rows: mean over seeds of the graded games' delivery
    reward, its std over seeds, the mean ẑ (evaluation discriminator), the top-1 accuracy, the
    success rate (graded games with a delivery) and the convergence round (the first iteration whose
    10-iteration moving average of the composite reward is within 5 % of its best)."""
    done = [r for r in children if r.info.status == "FINISHED" and "eval/return" in r.data.metrics]
    styles = sorted({k.removeprefix("eval/style_vector_") for r in done for k in r.data.metrics
                     if k.startswith("eval/style_vector_")})
    order = ["selfish", "cooperative", "enjoyable", "efficient"]
    styles = [s for s in order if s in styles]
    text = ""
    for key, table, title, header in (
            ("schedule.w", "table3", "Table 3 (Overcooked, constant style weight)",
             ["style weight", "seeds", "avg reward", "std", "avg predicted prob", "accuracy",
              "paper avg reward", "paper std", "paper avg predicted prob", "paper accuracy"]),
            ("finetune.lr", "table4", "Table 4 (Overcooked, learning rate)",
             ["learning rate", "seeds", "success rate (%)", "avg reward", "convergence round",
              "paper success rate (%)", "paper avg reward", "paper convergence round"])):
        groups: dict[str, list] = {}
        for r in done:
            if r.data.params.get(key) not in (None, "None"):
                groups.setdefault(r.data.params[key], []).append(r)
        if len(groups) < 2:
            continue
        rows, ours = [], paper(table)
        for value, runs in sorted(groups.items(), key=lambda kv: -float(kv[0]) if key == "finetune.lr" else float(kv[0])):
            get = lambda m: [r.data.metrics[m] for r in runs if m in r.data.metrics]  # noqa: E731
            returns = get("eval/return")
            seeds = ",".join(sorted({r.data.params.get("seed", "?") for r in runs}, key=str))
            row_paper = next((v for k, v in ours.items() if float(k) == float(value)), [None] * 4)
            if table == "table3":
                vector = "[" + ", ".join(f"{statistics.fmean(get(f'eval/style_vector_{s}')):.2f}" for s in styles) + "]"
                rows.append([value, seeds, f"{statistics.fmean(returns):.1f}",
                             f"{statistics.pstdev(returns):.2f}", vector, fmt(get("eval/top1_accuracy")),
                             *(x if x is not None else "–" for x in row_paper)])
            else:
                success = [100 * v for v in get("eval/success_rate")]
                rows.append([value, seeds, fmt(success), f"{statistics.fmean(returns):.1f}",
                             fmt(get("train/convergence_round")),
                             *(x if x is not None else "–" for x in row_paper)])
        text += f"### {title}, beside the paper's\n\n" + markdown(header, rows) + "\n"
    return text + partner_style_table(done, styles)


def partner_style_table(done, styles: list[str]) -> str:
    """Overcooked fine-tunes per target partner style (issue 5's goal): the mean ẑ of the graded
    games (evaluation discriminator) and whether it peaks on the target, beside the base team's
    player 0 under the same grader; the team's delivery reward against the base team's (the task
    floor is half of it). A row per target and per value of the other params that vary (a
    weight, a schedule), so merged sweeps keep their conditions apart."""
    done = [r for r in done if r.data.params.get("style.name") in styles]
    other = [k for k in varying_params(done) if not k.startswith("style.")]
    groups: dict[tuple, list] = {}
    for r in done:
        groups.setdefault((r.data.params["style.name"], *(r.data.params.get(k, "–") for k in other)), []).append(r)
    if len({key[0] for key in groups}) < 2:
        return ""
    header = ["target", *other, "seeds", "avg predicted prob", "peaks on target", "base's predicted prob",
              "top-1 acc (base)", "avg reward", "base reward", "reward ÷ base"]
    rows = []
    for key in sorted(groups, key=lambda key: (styles.index(key[0]), key[1:])):
        runs, name = groups[key], key[0]
        get = lambda m: [r.data.metrics[m] for r in runs if m in r.data.metrics]  # noqa: E731
        mean_vector = lambda prefix: [statistics.fmean(get(f"{prefix}style_vector_{s}") or [float("nan")])  # noqa: E731
                                      for s in styles]
        ours, base = mean_vector("eval/"), mean_vector("eval/base/")
        show = lambda v: "[" + ", ".join(f"{x:.2f}" for x in v) + "]"  # noqa: E731
        returns, base_returns = statistics.fmean(get("eval/return")), statistics.fmean(get("eval/base/return") or [float("nan")])
        rows.append([name, *key[1:], ",".join(sorted({r.data.params.get("seed", "?") for r in runs}, key=str)), show(ours),
                     "yes" if max(range(len(styles)), key=ours.__getitem__) == styles.index(name) else "no", show(base),
                     f"{fmt(get('eval/top1_accuracy'))} ({fmt(get('eval/base/top1_accuracy'))})",
                     f"{returns:.1f}", f"{base_returns:.1f}", f"{returns / base_returns:.2f}" if base_returns else "–"])
    return ("### Overcooked: per target partner style (evaluation discriminator)\n\n"
            f"Styles in order {', '.join(styles)}.\n\n" + markdown(header, rows) + "\n")


def return_bars(children, path: Path) -> Path | None:
    """Figs. 4/5: per target style, the return of Original RL (`eval/base/return`) and of the
    fine-tunes (`eval/return`) over seeds, as a bar chart PNG at `path` (None without finished runs)."""
    from styleshot.plots import return_bars_png

    varying = varying_params(children)
    rows: dict[str, dict] = {}
    for r in children:
        if r.info.status == "FINISHED" and "eval/return" in r.data.metrics:
            other = [f"{k}={r.data.params.get(k)}" for k in varying if not k.startswith("style.")]
            label = ", ".join(([r.data.params.get("style.name", "?")] if "style.name" in varying or not other else []) + other)
            row = rows.setdefault(label, {"label": label, "Original RL": [], "Fine-tune RL": []})
            row["Fine-tune RL"].append(r.data.metrics["eval/return"])
            if "eval/base/return" in r.data.metrics:
                row["Original RL"].append(r.data.metrics["eval/base/return"])
    if not rows:
        return None
    return return_bars_png(list(rows.values()), path, "episode return, mean ± std over seeds")


def markdown(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def log_report_figure(client, parent, children, out: str | None) -> Path | None:
    """The return bar chart of a fine-tune sweep: beside `--out` (its stem + `_returns.png`) and
    logged to the sweep's parent run as `report/returns.png`."""
    import tempfile

    folder = Path(out).parent if out else Path(tempfile.mkdtemp(prefix="styleshot-report-"))
    folder.mkdir(parents=True, exist_ok=True)
    name = f"{Path(out).stem}_returns.png" if out else "returns.png"
    path = return_bars(children, folder / name)
    if path is None:
        return None
    with tempfile.TemporaryDirectory(prefix="styleshot-report-") as tmp:
        staged = Path(tmp) / "returns.png"
        staged.write_bytes(path.read_bytes())
        client.log_artifact(parent.info.run_id, str(staged), "report")
    return path


def main(argv: list[str] | None = None) -> int:
    from mlflow.tracking import MlflowClient

    try:
        args = parse_args(sys.argv[1:] if argv is None else argv)
        client = MlflowClient(tracking_uri=args.opts["tracking.uri"])
        parents = [find_sweep(client, sweep.strip()) for sweep in args.opts["sweep"].split(",")]
        children = []
        for parent in parents:
            found = children_of(client, parent)
            if not found:
                raise StyleshotError(f"Sweep {parent.info.run_id} has no child runs.")
            children += found
        metrics = args.opts["metrics"].split(",") if args.opts["metrics"] else None
        header, rows, csv_rows = sweep_table(children, metrics)
    except StyleshotError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    sweeps = "; ".join(f"`{p.info.run_name}` ({p.info.run_id}, {p.info.status}): `{p.data.tags.get('hydra.overrides', '')}`"
                       for p in parents)
    title = f"Sweep{'s' if len(parents) > 1 else ''} {sweeps}, {len(children)} runs, mean ± std over seeds"
    text = f"{title}\n\n{markdown(header, rows)}\n"
    if all(r.data.tags.get("styleshot.stage") == "discriminator" for r in children):
        text += "\n" + table1(children)
    figure = None
    if all(r.data.tags.get("styleshot.stage") == "finetune" for r in children):
        text += "\n" + finetune_table(children)
        if any(r.data.params.get("env.name") == "overcooked" for r in children):
            text += "\n" + team_tables(children)
        figure = log_report_figure(client, parents[0], children, args.out)
    print(text)
    if figure is not None:
        print(f"wrote {figure} (also logged to run {parents[0].info.run_id} as report/returns.png)")
    if args.out:
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text)
        with open(out.with_suffix(".csv"), "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(csv_rows[0]))
            writer.writeheader()
            writer.writerows(csv_rows)
        print(f"wrote {out} and {out.with_suffix('.csv')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
