"""MLflow runs → paper tables: `python -m styleshot.report sweep=last|ID[,ID...] [tracking.uri=URI] [metrics=a,b] [--out PATH.md]`.

The sweeps' children become one DataFrame (a row per run) that every table groups by the params that
vary, the seed excluded, through `aggregate`: mean ± sample std over seeds, n, Student-t 95% interval.
`--out` writes the markdown and a CSV beside it; a fine-tune sweep's return bars go beside them too.
"""

from __future__ import annotations

import argparse
import ast
import os
import sys
from pathlib import Path

import pandas as pd

from styleshot import StyleshotError
from styleshot.stats import paired_t_interval, t_half_width, t_interval

SEED_PARAMS = ("seed", "pipeline.seed", "discriminator.fit_seed")  # the fit seed is the job seed: not a group
DEFAULT_METRICS = ("eval/return", "eval/return_std", "train/episode_return", "eval/style_cos", "eval/style_mse",
                   "test/accuracy", "test/macro_f1", "test/weighted_f1", "test/log_loss", "val/macro_f1", "fit_seconds")
COLUMNS = [*(f"params.{k}" for k in ("seed", "style.name", "env.name", "env.styles", "schedule.w", "finetune.lr")),
           *(f"metrics.eval/{k}" for k in ("return", "base/return", "style_cos", "base/style_cos", "success_rate"))]
PAPER_TABLES = Path(__file__).resolve().parents[1] / "experiments" / "paper_tables.yaml"


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m styleshot.report", description=__doc__.splitlines()[0])
    parser.add_argument("items", nargs="*", help="sweep=last|RUN_ID[,RUN_ID...]  tracking.uri=URI  metrics=a,b")
    parser.add_argument("--out", help="write the markdown table here and a CSV beside it")
    args = parser.parse_args(argv)
    args.opts = {"sweep": "last", "tracking.uri": f"sqlite:///{os.path.abspath('mlruns/mlflow.db')}", "metrics": None}
    for item in args.items:
        key, sep, value = item.partition("=")
        if not sep or key not in args.opts:
            raise StyleshotError(f"Unknown report argument '{item}': expected sweep=last|ID, tracking.uri=URI or metrics=a,b.")
        args.opts[key] = value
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


def runs_frame(runs) -> pd.DataFrame:
    """A row per run in `mlflow.search_runs`' columns (run_id, status, start_time, tags.styleshot.stage,
    params.<k>, metrics.<k>, COLUMNS at least), oldest first; a param a run lacks reads "–"."""
    frame = pd.DataFrame([{"run_id": r.info.run_id, "status": r.info.status, "start_time": r.info.start_time,
                           "tags.styleshot.stage": r.data.tags.get("styleshot.stage"),
                           **{f"params.{k}": v for k, v in r.data.params.items()},
                           **{f"metrics.{k}": v for k, v in r.data.metrics.items()}} for r in runs])
    frame = frame.reindex(columns=[*frame, *(c for c in COLUMNS if c not in frame)])
    params = [c for c in frame if c.startswith("params.")]
    frame[params] = frame[params].astype(object).fillna("–")  # a column every run lacks is float NaN
    return frame.sort_values("start_time", kind="stable", ignore_index=True)


def varying(frame: pd.DataFrame) -> list[str]:
    """The params (the seeds excluded) whose values differ across the runs of `frame`, sorted."""
    return [c.removeprefix("params.") for c in sorted(frame) if c.startswith("params.")
            and c.removeprefix("params.") not in SEED_PARAMS and frame[c].nunique(dropna=False) > 1]


def finished_finetunes(frame: pd.DataFrame) -> pd.DataFrame:
    return frame[frame["status"].eq("FINISHED") & frame["metrics.eval/return"].notna()]


def aggregate(frame: pd.DataFrame, by: list[str], metrics: list[str], confidence: float = 0.95) -> pd.DataFrame:
    """A row per group of runs sharing the params `by` (first-seen order): the `by` values, `seeds`,
    `finished` (runs FINISHED), `n` (runs), then per metric `<m> mean`, `<m> std` (sample std, ddof=1;
    0 for a single value, whose interval is NaN), `<m> n` (runs that have it) and `<m> low`/`<m> high`
    (the Student-t interval of the mean at `confidence`, n − 1 dof; NaN for n < 2)."""
    keys, cols = [f"params.{k}" for k in by], [f"metrics.{m}" for m in metrics]
    data = frame.reindex(columns=[*keys, *cols, "params.seed", "status"])
    data[cols] = data[cols].astype(float)
    data = data.assign(finished=data["status"].eq("FINISHED"))
    grouped = data.groupby(keys or (lambda _: 0), sort=False, dropna=False)
    mean, std, n = grouped[cols].mean(), grouped[cols].std(ddof=1), grouped[cols].count()
    std = std.mask(n == 1, 0.0)
    half = pd.DataFrame(t_half_width(std, n, confidence), index=std.index, columns=cols)
    out = {"seeds": grouped["params.seed"].agg(lambda s: ",".join(sorted(set(s)))),
           "finished": grouped["finished"].sum().astype(int), "n": grouped.size()}
    for m, c in zip(metrics, cols):
        out |= {f"{m} mean": mean[c], f"{m} std": std[c], f"{m} n": n[c],
                f"{m} low": mean[c] - half[c], f"{m} high": mean[c] + half[c]}
    table = pd.DataFrame(out)
    table.index.names = by or [None]
    return table.reset_index(drop=not by)


def cell(row, metric: str, style: str = "std") -> str:
    """A metric of an `aggregate` row ("–" without values): "mean ± std", with "(n=k)" where fewer of the
    row's runs have it; `style="count"`: the bare number when every run has the same (a support);
    `style="ci"`: "mean [low, high] (n=k)", the Student-t interval."""
    mean, std, low, high, k = (row[f"{metric} {s}"] for s in ("mean", "std", "low", "high", "n"))
    if not k:
        return "–"
    if style == "ci":
        return f"{mean:+.3f} " + (f"[{low:+.3f}, {high:+.3f}]" if k > 1 else "[–, –]") + f" (n={k})"
    if style == "count" and std == 0:
        return str(int(mean))
    return f"{mean:.4g} ± {std:.2g}" + ("" if k == row["n"] else f" (n={k})")


def markdown(header: list[str], rows: list[list]) -> str:
    """`rows` as a markdown table; a missing cell (None, or the NaN pandas makes of it in a numeric column) reads "–"."""
    missing = lambda c: c is None or (isinstance(c, float) and c != c)  # noqa: E731
    table = pd.DataFrame(rows, columns=header).map(lambda c: "–" if missing(c) else str(c))
    return table.to_markdown(index=False, disable_numparse=True)


def paper(table: str) -> dict:
    """The paper's rows of `table` (experiments/paper_tables.yaml), keyed as strings."""
    import yaml

    data = yaml.safe_load(PAPER_TABLES.read_text()) if PAPER_TABLES.exists() else {}
    return {str(k): v for k, v in (data.get(table) or {}).items()}


def sweep_table(frame: pd.DataFrame, metrics: list[str] | None = None) -> tuple[str, pd.DataFrame]:
    """(markdown, the aggregate for the CSV) of all the runs, each metric as mean ± std."""
    if metrics is None:
        present = [c.removeprefix("metrics.") for c in frame if c.startswith("metrics.") and frame[c].notna().any()]
        metrics = [m for m in DEFAULT_METRICS if m in present] + sorted(
            m for m in present if m.startswith("eval/") and m.count("/") == 1 and m not in DEFAULT_METRICS)
    by = varying(frame)
    table = aggregate(frame, by, metrics)
    rows = [[*(row[k] for k in by), row["seeds"], f"{row['finished']}/{row['n']}", *(cell(row, m) for m in metrics)]
            for _, row in table.iterrows()]
    return markdown([*by, "seeds", "finished", *metrics], rows), table


def table1(frame: pd.DataFrame, split: str = "test") -> str:
    """Table 1 per group of finished discriminator runs (mean ± std over seeds), beside the paper's rows."""
    by, done = varying(frame), frame[frame["status"] == "FINISHED"]
    order = str(done["params.env.styles"].iloc[0]) if len(done) else ""
    styles = sorted((c.removeprefix(f"metrics.{split}/f1_") for c in done if c.startswith(f"metrics.{split}/f1_")),
                    key=lambda s: (order.find(s), s))
    kinds = ["precision", "recall", "f1", "support"]
    summary = [f"{split}/{k}" for k in ("accuracy", "support", "log_loss")] + [
        f"{split}/{avg}_{k}" for avg in ("macro", "weighted") for k in kinds[:3]]
    table, ours = aggregate(done, by, [f"{split}/{k}_{s}" for s in styles for k in kinds] + summary), paper("table1")
    header = ["label", "precision", "recall", "F1", "support", "paper P", "paper R", "paper F1", "paper support"]
    out = []
    for _, row in table.iterrows():
        get = lambda m: cell(row, f"{split}/{m}")  # noqa: E731
        mine = [s for s in styles if row[f"{split}/f1_{s} n"]]
        rows = [[f"{k} ({s})", get(f"precision_{s}"), get(f"recall_{s}"), get(f"f1_{s}"),
                 cell(row, f"{split}/support_{s}", "count"), *ours.get(str(k), [None] * 4)] for k, s in enumerate(mine)]
        rows.append(["accuracy", "", "", get("accuracy"), cell(row, f"{split}/support", "count"), "", "",
                     *ours.get("accuracy", [None] * 4)[2:]])
        rows += [[avg, get(f"{prefix}_precision"), get(f"{prefix}_recall"), get(f"{prefix}_f1"),
                  cell(row, f"{split}/support", "count"), *ours.get(avg, [None] * 4)]
                 for avg, prefix in (("macro avg", "macro"), ("weighted avg", "weighted"))]
        name = ", ".join(f"{k}={row[k]}" for k in by) or "all runs"
        out.append(f"### Table 1, {name} ({split} windows, seeds {row['seeds']}, {row['n']} runs; "
                   f"{split} log loss {get('log_loss')})\n\n{markdown(header, rows)}\n")
    return "\n".join(out)


def finetune_table(frame: pd.DataFrame) -> str:
    """Fine-tunes per group (mean ± std over seeds) beside the Original-RL control (`eval/base/*`,
    the same seed's base policy under the same grader), the paired t-interval of the cos gain over it
    (the t-interval of each run's `eval/style_cos` − `eval/base/style_cos`, as `stats.paired_t_interval`),
    and the paper's Table 2 / Table 5 numbers where the group is one of their rows."""
    by, done = varying(frame), finished_finetunes(frame)
    done = done.assign(**{"metrics.gain/style_cos": done["metrics.eval/style_cos"] - done["metrics.eval/base/style_cos"]})
    metrics = ["eval/return", "eval/base/return", "eval/style_cos", "eval/base/style_cos", "gain/style_cos",
               "eval/style_mse", "eval/top1_accuracy", "eval/top2_accuracy",
               "eval/deterministic/return", "eval/deterministic/style_cos", "eval/base/deterministic/style_cos"]
    t2, t5, f7 = paper("table2"), paper("table5"), paper("fig7")
    rows = []
    for _, row in aggregate(done, by, metrics).iterrows():
        name = row["style.name"] if "style.name" in by else done["params.style.name"].iloc[0]
        vector = row["style.vector"] if "style.vector" in by else done.get("params.style.vector", pd.Series([None])).iloc[0]
        p2, p5 = t2.get(name, [None] * 4), t5.get(name, [None] * 2)
        if name == "vector" and vector in f7:  # Fig. 7's interpolated vectors: a return without a std
            p5 = [f7[vector], "–"]
        acc = cell(row, "eval/top1_accuracy") if row["eval/top1_accuracy n"] else cell(row, "eval/top2_accuracy")
        rows.append([*(row[k] for k in by), row["seeds"], row["n"], *(cell(row, m) for m in metrics[:4]),
                     cell(row, "gain/style_cos", "ci"), cell(row, "eval/style_mse"), acc, p2[1], p2[0],
                     f"{p5[0]} ± {p5[1]}" if p5[0] is not None else None, cell(row, "eval/deterministic/return"),
                     f"{cell(row, 'eval/deterministic/style_cos')} ({cell(row, 'eval/base/deterministic/style_cos')})"])
    header = [*by, "seeds", "n", "return", "base return", "style cos", "base cos", "cos gain [95% t-CI]",
              "style MSE", "top-1/top-2 acc", "paper cos", "paper MSE", "paper return", "return (mode)",
              "cos, mode (base)"]
    return ("### Fine-tunes beside the Original-RL control (the grader; sampled actions, then the mode)\n\n"
            + markdown(header, rows) + "\n")


BEHAVIOUR = ("action_change", "energy", "abs_angle", "x_vel")  # styleshot.envs.hopper.behaviour_statistics


def behaviour_table(frame: pd.DataFrame) -> str:
    """Hopper: each behaviour statistic of the graded policy over its base's (the same seed), mean ± std
    over seeds, sampled and in the mode: the gait beside ẑ (a fine-tune that only survives longer shows
    up here as such). Empty without the statistics."""
    by, done = varying(frame), finished_finetunes(frame)
    views = (("", "sampled"), ("/deterministic", "mode"))
    metrics = [f"eval{v}/stats/{k}_ratio" for v, _ in views for k in BEHAVIOUR]
    if not done.reindex(columns=[f"metrics.{m}" for m in metrics]).notna().any().any():
        return ""
    rows = [[*(row[k] for k in by), row["n"], *(cell(row, m) for m in metrics)]
            for _, row in aggregate(done, by, metrics).iterrows()]
    header = [*by, "n", *(f"{k} ÷ base ({name})" for _, name in views for k in BEHAVIOUR)]
    return "### Behaviour beside ẑ: each statistic ÷ the base's (sampled, then the mode)\n\n" + markdown(header, rows) + "\n"


def style_reward_table(frame: pd.DataFrame) -> str:
    """The steering-reward diagnostic per group of fine-tunes: return and cos beside the Original-RL
    control's, top-1/top-2 accuracy, and `train/style_reward` per step in the first and the last
    fifth of the iterations (mean ± std over seeds): does the reward SAC trains on climb?"""
    by, done = varying(frame), finished_finetunes(frame)
    metrics = ["eval/return", "eval/base/return", "eval/style_cos", "eval/base/style_cos", "eval/top1_accuracy",
               "eval/top2_accuracy", "train/style_reward_first_fifth", "train/style_reward_last_fifth"]
    rows = []
    for _, row in aggregate(done, by, metrics).iterrows():
        acc = cell(row, "eval/top1_accuracy") if row["eval/top1_accuracy n"] else cell(row, "eval/top2_accuracy")
        rows.append([*(row[k] for k in by), row["n"], *(cell(row, m) for m in metrics[:4]), acc,
                     f"{cell(row, metrics[6])} → {cell(row, metrics[7])}"])
    header = [*by, "n", "return", "base return", "cos", "base cos", "top-1/top-2 acc", "style_r per step, first → last fifth"]
    return "### Does the style reward climb? (the steering-reward diagnostic)\n\n" + markdown(header, rows) + "\n"


BASELINES = {"bc": "BC", "multitask": "Multi-task", "gail": "GAIL"}  # stage=baseline's methods, as the tables name them


def method_prefix(method: str) -> str:
    """Where a method's grade is read: Original RL is the fine-tunes' `eval/base/*`, every other method its `eval/*`."""
    return "eval/base" if method == "Original RL" else "eval"


def method_runs(done: pd.DataFrame) -> dict:
    """The methods among a sweep's finished runs, in the tables' order: {"Original RL": the fine-tunes (their
    `eval/base/*` is the base's grade), then each baseline present by `baseline.name` ("BC", "Multi-task",
    "GAIL"; a baseline run without the param is BC's), then "Fine-tune RL": the fine-tunes}."""
    stage = done["tags.styleshot.stage"]
    baselines = done[stage.eq("baseline")]
    names = baselines.get("params.baseline.name", pd.Series("bc", index=baselines.index)).replace("–", "bc")
    return {"Original RL": done[stage.eq("finetune")],
            **{BASELINES.get(name, name): baselines[names.eq(name)] for name in names.drop_duplicates()},
            "Fine-tune RL": done[stage.eq("finetune")]}


def target_labels(done: pd.DataFrame) -> pd.Series:
    """Each run's target as the comparison tables name it: the style's name; a demo's file stem ("smooth.h5
    demo"); an unseen random vector's index ("random 3"); a written vector itself."""
    get = lambda key: done.get(f"params.{key}", pd.Series("–", index=done.index)).astype(str)  # noqa: E731
    name, demo, index, vector = get("style.name"), get("style.demo"), get("style.index"), get("style.vector")
    return name.mask(name.eq("demo"), demo.map(lambda p: f"{Path(p).name} demo")).mask(
        name.eq("random"), "random " + index).mask(name.eq("vector"), vector)


def baseline_table(frame: pd.DataFrame) -> str:
    """Fig. 4 as a table: per target style, Original RL, BC and the fine-tune (return sampled and mode,
    cos, top-1 accuracy; mean ± std over seeds), then the fine-tune's paired gains over each (the
    t-interval of the per-seed differences, paired on seed), beside the paper's Table 5 return."""
    done = finished_finetunes(frame)
    done = done.assign(target=target_labels(done))
    runs = method_runs(done)
    metrics = ["return", "deterministic/return", "style_cos", "deterministic/style_cos", "top1_accuracy", "style_mse"]
    t5, rows, gains = paper("table5"), [], []
    for style in done["target"].drop_duplicates():
        per = {}
        for method, method_done in runs.items():
            prefix, mine = method_prefix(method), method_done[method_done["target"].eq(style)]
            mine = mine.assign(**{f"metrics.m/{m}": mine.get(f"metrics.{prefix}/{m}") for m in metrics})
            per[method] = mine.set_index("params.seed")
            paper_return = f"{t5[style][0]} ± {t5[style][1]}" if method == "Fine-tune RL" and style in t5 else None
            if mine.empty:
                rows.append([style, method, 0, *(["–"] * len(metrics)), paper_return])
                continue
            row = aggregate(mine, [], [f"m/{m}" for m in metrics]).iloc[0]
            rows.append([style, method, row["n"], *(cell(row, f"m/{m}") for m in metrics), paper_return])
        for rival in [m for m in runs if m != "Fine-tune RL"][::-1]:
            pair = per["Fine-tune RL"].join(per[rival], how="inner", rsuffix=" rival")
            line = [style, f"Fine-tune RL − {rival}"]
            for m in ("style_cos", "return", "deterministic/return"):
                mean, low, high, n = paired_t_interval(pair[f"metrics.m/{m}"], pair[f"metrics.m/{m} rival"])
                line.append(f"{mean:+.4g} [{low:+.4g}, {high:+.4g}] (n={n})" if n > 1 else
                            (f"{mean:+.4g} [–, –] (n={n})" if n else "–"))
            gains.append(line)
    header = ["target", "method", "n", "return", "return (mode)", "cos", "cos (mode)", "top-1 acc", "MSE", "paper return (Table 5)"]
    gain_header = ["target", "paired difference", "cos [95% t-CI]", "return [95% t-CI]", "return, mode [95% t-CI]"]
    return ("### Fig. 4 (and Fig. 5, one-shot): the baselines and Original RL beside the fine-tune (the grader; sampled "
            "actions unless marked mode)\n\n"
            + markdown(header, rows) + "\n\nThe fine-tune's gains, paired on seed:\n\n"
            + markdown(gain_header, gains) + "\n")


CONTROL = "α = 0 control"  # a paper fine-tune at reward.alpha 0: the task alone


def method_labels(done: pd.DataFrame) -> pd.Series:
    """Each fine-tune's method as the method table names it: its `finetune.method.name` (paper where the run
    predates the group), the paper's at reward.alpha 0 is the α = 0 control, another method at α 0 is marked so."""
    method = done.get("params.finetune.method.name", pd.Series("paper", index=done.index)).replace("–", "paper")
    alpha = pd.to_numeric(done.get("params.reward.alpha", pd.Series(None, index=done.index)), errors="coerce")
    zero = alpha.eq(0)
    return method.mask(zero & method.eq("paper"), CONTROL).mask(zero & method.ne("paper"), method + " (α = 0)")


def method_frame(frame: pd.DataFrame) -> pd.DataFrame | None:
    """The finished fine-tunes with their target, method and per-run figures of the method table: the return ÷ the
    base's and whether the target styles are the top of the mean ẑ (`m/top`: 1 or 0), in both views (`eval`,
    `eval/deterministic`); None unless they hold more than one method (the α = 0 control counts as one)."""
    done = finished_finetunes(frame)
    done = done[done["tags.styleshot.stage"].eq("finetune")]
    if done.empty or method_labels(done).nunique() < 2:
        return None
    done = done.assign(target=target_labels(done), method=method_labels(done))
    extra = {}
    for view, name in (("eval", "sampled"), ("eval/deterministic", "mode")):
        base = view.replace("eval", "eval/base", 1)
        base_return = done.get(f"metrics.{base}/return", pd.Series(float("nan"), index=done.index)).astype(float)
        own = done.get(f"metrics.{view}/return", pd.Series(float("nan"), index=done.index)).astype(float)
        extra[f"metrics.m/return_ratio_{name}"] = own / base_return.replace(0, float("nan"))
        extra[f"metrics.m/top_{name}"] = [target_on_top(row, view) for _, row in done.iterrows()]
    return done.assign(**extra)


def target_on_top(row, view: str) -> float:
    """1.0 where the run's target styles (its `target/*` entries above half the largest) are the top of its mean ẑ
    in `view`, else 0.0; NaN without the env's styles."""
    styles = ast.literal_eval(str(row["params.env.styles"])) if row["params.env.styles"] != "–" else []
    if not styles:
        return float("nan")
    target = [float(row.get(f"metrics.target/{s}", float("nan"))) for s in styles]
    z = [float(row.get(f"metrics.{view}/style_vector_{s}", float("nan"))) for s in styles]
    wanted = {s for s, v in zip(styles, target) if v > max(target) * 0.5}
    ranked = sorted(range(len(styles)), key=lambda i: -z[i] if z[i] == z[i] else float("inf"))
    return float({styles[i] for i in ranked[:len(wanted)]} == wanted)


def methods_table(frame: pd.DataFrame) -> str:
    """Issue 39's comparison, where the fine-tunes hold more than one method (or the α = 0 control): per target
    and method, the return ÷ the base's, cos, the share of runs with the target on top of the mean ẑ (both views);
    then each method's paired gains over the α = 0 control and over the paper's form (paired on seed, Student-t).
    Empty with one method."""
    done = method_frame(frame)
    if done is None:
        return ""
    views = ("sampled", "mode")
    metrics = [*(f"m/return_ratio_{v}" for v in views), "eval/style_cos", "eval/deterministic/style_cos",
               *(f"m/top_{v}" for v in views)]
    rows, gains = [], []
    for target in done["target"].drop_duplicates():
        mine = done[done["target"].eq(target)]
        per = {}
        for method in mine["method"].drop_duplicates():
            runs = mine[mine["method"].eq(method)]
            per[method] = runs.set_index("params.seed")
            row = aggregate(runs, [], metrics).iloc[0]
            rows.append([target, method, row["n"], *(cell(row, m) for m in metrics)])
        for method in [m for m in per if m != CONTROL]:
            for rival in [r for r in (CONTROL, "paper") if r in per and r != method]:
                pair = per[method].join(per[rival], how="inner", rsuffix=" rival")
                line = [target, f"{method} − {rival}"]
                for m in ("eval/style_cos", "eval/deterministic/style_cos", "m/return_ratio_sampled", "m/return_ratio_mode"):
                    mean, low, high, n = paired_t_interval(pair[f"metrics.{m}"].astype(float), pair[f"metrics.{m} rival"].astype(float))
                    line.append(f"{mean:+.3f} [{low:+.3f}, {high:+.3f}] (n={n})" if n > 1 else
                                (f"{mean:+.3f} [–, –] (n={n})" if n else "–"))
                gains.append(line)
    header = ["target", "method", "n", "return ÷ base", "return ÷ base (mode)", "cos", "cos (mode)", "on top",
              "on top (mode)"]
    gain_header = ["target", "paired difference", "cos [95% t-CI]", "cos, mode [95% t-CI]", "return ÷ base [95% t-CI]",
                   "return ÷ base, mode [95% t-CI]"]
    return ("### The fine-tune methods (finetune/method) beside the α = 0 control (the grader; \"on top\": the share "
            "of runs whose target styles are the top of the mean ẑ)\n\n" + markdown(header, rows)
            + ("\n\nEach method's gains, paired on seed:\n\n" + markdown(gain_header, gains) if gains else "") + "\n")


def log_methods_scatter(client, parent, frame: pd.DataFrame, out: str | None) -> Path | None:
    """The trade-off a user chooses on: cos against the return ÷ the base's, one point per fine-tune and method
    (sampled actions), beside `--out` (its stem + `_methods.png`) and logged as `report/methods.png`; None with one
    method."""
    from styleshot.media.plots import method_scatter_png

    done = method_frame(frame)
    if done is None:
        return None
    points = {method: (runs["metrics.m/return_ratio_sampled"].tolist(), runs["metrics.eval/style_cos"].astype(float).tolist())
              for method, runs in done.groupby("method", sort=False)}
    path = method_scatter_png(points, report_folder(out) / (f"{Path(out).stem}_methods.png" if out else "methods.png"),
                              f"{len(done)} fine-tunes: style against task", "return ÷ the base's (sampled)", "cos(ẑ, target)")
    log_figure(client, parent, path, "methods.png")
    return path


def multitask_rows(frame: pd.DataFrame) -> pd.DataFrame:
    """Per target with fine-tunes and multi-task grades: each method's seed-mean cos (sampled and mode) and MSE,
    and the number of seeds paired; one row per target, in first-seen order (empty without both methods)."""
    done = finished_finetunes(frame)
    done = done.assign(target=target_labels(done))
    runs = method_runs(done)
    if "Multi-task" not in runs or runs["Fine-tune RL"].empty:
        return pd.DataFrame()
    keys = {"cos": "style_cos", "mse": "style_mse", "mode_cos": "deterministic/style_cos"}
    out = []
    for target in runs["Fine-tune RL"]["target"].drop_duplicates():
        ft, multi = (runs[m][runs[m]["target"].eq(target)].set_index("params.seed") for m in ("Fine-tune RL", "Multi-task"))
        seeds = ft.index.intersection(multi.index)
        if seeds.empty:
            continue
        row = {"target": target, "style.name": ft["params.style.name"].iloc[0], "n": len(seeds)}
        for key, metric in keys.items():
            row[f"ft {key}"] = ft.loc[seeds, f"metrics.eval/{metric}"].astype(float).mean()
            row[f"multi {key}"] = multi.loc[seeds, f"metrics.eval/{metric}"].astype(float).mean()
        out.append(row)
    return pd.DataFrame(out)


def multitask_table(frame: pd.DataFrame) -> str:
    """Table 2 / Fig. 6: per target, the fine-tune against the multi-task policy graded zero-shot (seed means of
    the seeds both have), who wins on cos (higher) and MSE (lower), beside the paper's Table 2 and its wins; then,
    over the targets, each method's mean cos and MSE with the Student-t interval (n = targets), the paired
    difference, and the share of targets the fine-tune wins."""
    table = multitask_rows(frame)
    if table.empty:
        return ""
    t2, yes = paper("table2"), lambda b: "yes" if b else "no"  # noqa: E731

    def interval(values) -> str:
        mean, low, high, n = t_interval(values)
        return f"{mean:.4g} [{low:.4g}, {high:.4g}]" if n > 1 else f"{mean:.4g}"

    rows = []
    for _, r in table.iterrows():
        p = t2.get(r["style.name"]) if r["style.name"] in t2 else None
        rows.append([r["target"], r["n"], f"{r['ft cos']:.3f}", f"{r['multi cos']:.3f}", yes(r["ft cos"] > r["multi cos"]),
                     f"{r['ft mse']:.4f}", f"{r['multi mse']:.4f}", yes(r["ft mse"] < r["multi mse"]),
                     f"{r['ft mode_cos']:.3f} / {r['multi mode_cos']:.3f}",
                     *(p if p else [None] * 4), *((yes(p[1] > p[3]), yes(p[0] < p[2])) if p else (None, None))])
    header = ["target", "seeds", "fine-tune cos", "multi cos", "cos win", "fine-tune MSE", "multi MSE", "MSE win",
              "cos, mode (fine-tune / multi)", "paper MSE", "paper cos", "paper multi MSE", "paper multi cos",
              "paper cos win", "paper MSE win"]
    summary, ungraded = [], set()
    for label, key, better in (("cos", "cos", 1), ("MSE", "mse", -1), ("cos, mode", "mode_cos", 1)):
        ft, multi = table[f"ft {key}"], table[f"multi {key}"]
        graded = ft.notna() & multi.notna()  # both means over the same targets, the ones both could be graded on
        ungraded |= set(table.loc[~graded, "target"])
        mean, low, high, n = paired_t_interval(ft[graded], multi[graded])
        wins = int(((ft - multi) * better > 0).sum())  # an ungraded side wins nothing
        summary.append([label, int(graded.sum()), interval(ft[graded]), interval(multi[graded]),
                        f"{mean:+.4g} [{low:+.4g}, {high:+.4g}]" if n > 1 else f"{mean:+.4g}",
                        f"{wins} of {len(table)} ({100 * wins / len(table):.0f} %)"])
    summary_header = ["metric", "targets", "fine-tune mean [95% t-CI]", "multi-task mean [95% t-CI]",
                      "fine-tune − multi [95% t-CI]", "fine-tune wins"]
    note = ("" if not ungraded else f"\nNot graded on one side (no episode reached a style window), left out of the means "
            f"and counted as no win: {', '.join(sorted(map(str, ungraded)))}.\n")
    return ("### Table 2 / Fig. 6: the fine-tune against the multi-task policy zero-shot (the grader; seed means)\n\n"
            + markdown(header, rows) + "\n\nOver the targets (each target's seed mean is one value):\n\n"
            + markdown(summary_header, summary) + "\n" + note)


def log_scatter_figure(client, parent, frame: pd.DataFrame, out: str | None) -> Path | None:
    """Fig. 6's scatter (a point per target: the multi-task policy's cos, the fine-tune's): beside `--out` (its
    stem + `_scatter.png`) and logged to the parent run as `report/scatter.png`; None without both methods."""
    from styleshot.media.plots import scatter_png

    table = multitask_rows(frame)
    if not table.empty:
        table = table[table["multi cos"].notna() & table["ft cos"].notna()]  # a point needs both grades
    if table.empty:
        return None
    path = scatter_png(table["multi cos"].tolist(), table["ft cos"].tolist(),
                       report_folder(out) / (f"{Path(out).stem}_scatter.png" if out else "scatter.png"),
                       f"cos(ẑ, target) over {len(table)} graded targets", "multi-task (zero-shot)", "fine-tune")
    log_figure(client, parent, path, "scatter.png")
    return path


def team_tables(frame: pd.DataFrame) -> str:
    """Overcooked fine-tunes as the paper's Table 3 (per constant style weight: delivery reward, its
    std, mean ẑ, top-1 accuracy) and Table 4 (per learning rate: success rate, reward, convergence
    round), beside its rows, then `partner_style_table`."""
    done = finished_finetunes(frame)
    done = done.assign(**{"metrics.success_pct": 100 * done["metrics.eval/success_rate"]})
    styles = [s for s in ("selfish", "cooperative", "enjoyable", "efficient")
              if f"metrics.eval/style_vector_{s}" in done and done[f"metrics.eval/style_vector_{s}"].notna().any()]
    vector = [f"eval/style_vector_{s}" for s in styles]
    text = ""
    for key, name, title, header, metrics in (
            ("schedule.w", "table3", "Table 3 (Overcooked, constant style weight)",
             ["style weight", "seeds", "n", "avg reward", "std", "avg predicted prob", "accuracy",
              "paper avg reward", "paper std", "paper avg predicted prob", "paper accuracy"],
             ["eval/return", "eval/top1_accuracy", *vector]),
            ("finetune.lr", "table4", "Table 4 (Overcooked, learning rate)",
             ["learning rate", "seeds", "n", "success rate (%)", "avg reward", "convergence round",
              "paper success rate (%)", "paper avg reward", "paper convergence round"],
             ["success_pct", "eval/return", "train/convergence_round"])):
        runs = done[~done[f"params.{key}"].isin(["–", "None"])]
        table = aggregate(runs, [key], metrics)
        if len(table) < 2:
            continue
        table = table.sort_values(key, key=lambda v: -v.astype(float) if key == "finetune.lr" else v.astype(float))
        ours, width = paper(name), sum(h.startswith("paper") for h in header)
        rows = []
        for _, row in table.iterrows():
            theirs = next((v for k, v in ours.items() if float(k) == float(row[key])), [None] * width)
            if name == "table3":
                mine = [f"{row['eval/return mean']:.1f}", f"{row['eval/return std']:.2f}",
                        "[" + ", ".join(f"{row[f'{m} mean']:.2f}" for m in vector) + "]", cell(row, "eval/top1_accuracy")]
            else:
                mine = [cell(row, "success_pct"), f"{row['eval/return mean']:.1f}", cell(row, "train/convergence_round")]
            rows.append([row[key], row["seeds"], row["n"], *mine, *theirs])
        text += f"### {title}, beside the paper's\n\n" + markdown(header, rows) + "\n"
    return text + partner_style_table(done, styles)


def partner_style_table(done: pd.DataFrame, styles: list[str]) -> str:
    """Overcooked fine-tunes per target partner style and other varying params: the mean ẑ of the graded
    games and whether it peaks on the target, beside the base team's, and the reward against the base's."""
    done = done[done["params.style.name"].isin(styles)]
    if done["params.style.name"].nunique() < 2:
        return ""
    other = [k for k in varying(done) if not k.startswith("style.")]
    ours, base = [f"eval/style_vector_{s}" for s in styles], [f"eval/base/style_vector_{s}" for s in styles]
    metrics = [*ours, *base, "eval/top1_accuracy", "eval/base/top1_accuracy", "eval/return", "eval/base/return"]
    table = aggregate(done, ["style.name", *other], metrics)
    table = table.sort_values(["style.name", *other], key=lambda v: v.map(styles.index) if v.name == "style.name" else v)
    show = lambda row, ms: "[" + ", ".join(f"{row[f'{m} mean']:.2f}" for m in ms) + "]"  # noqa: E731
    rows = []
    for _, row in table.iterrows():
        mine, theirs = row["eval/return mean"], row["eval/base/return mean"]
        peak = max(range(len(styles)), key=lambda j: row[f"{ours[j]} mean"])
        rows.append([row["style.name"], *(row[k] for k in other), row["seeds"], row["n"], show(row, ours),
                     "yes" if styles[peak] == row["style.name"] else "no", show(row, base),
                     f"{cell(row, 'eval/top1_accuracy')} ({cell(row, 'eval/base/top1_accuracy')})",
                     f"{mine:.1f}", f"{theirs:.1f}", f"{mine / theirs:.2f}" if theirs else "–"])
    header = ["target", *other, "seeds", "n", "avg predicted prob", "peaks on target", "base's predicted prob",
              "top-1 acc (base)", "avg reward", "base reward", "reward ÷ base"]
    return ("### Overcooked: per target partner style (evaluation discriminator)\n\n"
            f"Styles in order {', '.join(styles)}.\n\n" + markdown(header, rows) + "\n")


def return_bars(frame: pd.DataFrame, path: Path) -> Path | None:
    """Figs. 4/5: per target style, the return of Original RL (`eval/base/return`) and of the
    fine-tunes (`eval/return`) over seeds, as a bar chart PNG at `path` (None without finished runs)."""
    from styleshot.media.plots import return_bars_png

    by, done = varying(frame), finished_finetunes(frame)
    if done.empty:
        return None
    other = [k for k in by if not k.startswith("style.")]
    labels = done.apply(lambda r: ", ".join(([r["params.style.name"]] if "style.name" in by or not other else [])
                                            + [f"{k}={r[f'params.{k}']}" for k in other]), axis=1)
    rows = [{"label": label, "Original RL": runs["metrics.eval/base/return"].dropna().tolist(),
             "Fine-tune RL": runs["metrics.eval/return"].tolist()} for label, runs in done.groupby(labels, sort=False)]
    return return_bars_png(rows, path, "episode return, mean ± std over seeds")


def method_bars(frame: pd.DataFrame, path: Path, metric: str, ylabel: str) -> Path | None:
    """Fig. 4's grouped bars: per target style, `metric` (e.g. `return`, `style_cos`) of Original RL,
    BC and the fine-tune over seeds, as a PNG at `path` (None without finished runs)."""
    from styleshot.media.plots import return_bars_png

    done = finished_finetunes(frame)
    if done.empty:
        return None
    done = done.assign(target=target_labels(done))
    runs = method_runs(done)
    rows = [{"label": style, **{method: mine.loc[mine["target"].eq(style), f"metrics.{method_prefix(method)}/{metric}"]
                                .dropna().tolist() for method, mine in runs.items()}}
            for style in done["target"].drop_duplicates()]
    return return_bars_png(rows, path, f"{ylabel}, mean ± std over seeds", ylabel)


def report_folder(out: str | None) -> Path:
    """Where a report's figures go: beside `--out`, else a fresh temporary folder."""
    import tempfile

    folder = Path(out).parent if out else Path(tempfile.mkdtemp(prefix="styleshot-report-"))
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def log_figure(client, parent, path: Path, name: str) -> None:
    """`path` logged to the sweep's parent run as `report/<name>`."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="styleshot-report-") as tmp:
        staged = Path(tmp) / name
        staged.write_bytes(path.read_bytes())
        client.log_artifact(parent.info.run_id, str(staged), "report")


def log_report_figure(client, parent, frame: pd.DataFrame, out: str | None) -> Path | None:
    """The return bar chart of a fine-tune sweep: beside `--out` (its stem + `_returns.png`) and
    logged to the sweep's parent run as `report/returns.png`."""
    path = return_bars(frame, report_folder(out) / (f"{Path(out).stem}_returns.png" if out else "returns.png"))
    if path is not None:
        log_figure(client, parent, path, "returns.png")
    return path


def log_method_figures(client, parent, frame: pd.DataFrame, out: str | None) -> list[Path]:
    """Fig. 4's two bar charts (return, cos) of a sweep of fine-tunes and baselines: beside `--out` (its
    stem + `_returns.png` / `_cos.png`) and logged to the parent run as `report/returns.png` / `report/cos.png`."""
    folder, stem, paths = report_folder(out), Path(out).stem + "_" if out else "", []
    for metric, ylabel, name in (("return", "average episode return", "returns.png"), ("style_cos", "cos(ẑ, target)", "cos.png")):
        if (path := method_bars(frame, folder / f"{stem}{name}", metric, ylabel)) is not None:
            log_figure(client, parent, path, name)
            paths.append(path)
    return paths


def main(argv: list[str] | None = None) -> int:
    from omegaconf import OmegaConf

    from styleshot.atomic import check_writable
    from styleshot.store.tracking import open_client

    try:
        args = parse_args(sys.argv[1:] if argv is None else argv)
        if args.out:
            check_writable(args.out, "--out")
        client = open_client(OmegaConf.create({"uri": args.opts["tracking.uri"]}))
        parents = [find_sweep(client, sweep.strip()) for sweep in args.opts["sweep"].split(",")]
        exps = [e.experiment_id for e in client.search_experiments()]
        children = [client.search_runs(exps, filter_string=f"tags.`mlflow.parentRunId` = '{p.info.run_id}'") for p in parents]
        if empty := [p.info.run_id for p, runs in zip(parents, children) if not runs]:
            raise StyleshotError(f"Sweep {empty[0]} has no child runs.")
        frame = runs_frame([run for runs in children for run in runs])
        text, table = sweep_table(frame, args.opts["metrics"].split(",") if args.opts["metrics"] else None)
    except StyleshotError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    sweeps = "; ".join(f"`{p.info.run_name}` ({p.info.run_id}, {p.info.status}): `{p.data.tags.get('hydra.overrides', '')}`"
                       for p in parents)
    text = (f"Sweep{'s' if len(parents) > 1 else ''} {sweeps}, {len(frame)} runs, mean ± std over seeds "
            f"(sample std; intervals: Student-t 95%, n − 1 dof)\n\n{text}\n")
    stages = set(frame["tags.styleshot.stage"])
    if stages == {"discriminator"}:
        text += "\n" + table1(frame)
    figures = []
    if stages == {"finetune", "baseline"}:
        text += "\n" + baseline_table(frame) + ("\n" + multi if (multi := multitask_table(frame)) else "")
        figures = log_method_figures(client, parents[0], frame, args.out)
        figures += [path] if (path := log_scatter_figure(client, parents[0], frame, args.out)) else []
    if stages in ({"finetune"}, {"baseline"}):
        text += "\n" + finetune_table(frame)
    if stages & {"finetune", "baseline"} and (behaviour := behaviour_table(frame)):
        text += "\n" + behaviour
    if stages == {"finetune"} and (methods := methods_table(frame)):
        text += "\n" + methods
    if stages == {"finetune"}:
        if frame.reindex(columns=["metrics.train/style_reward_last_fifth"]).notna().any().any():
            text += "\n" + style_reward_table(frame)
        if frame["params.env.name"].eq("overcooked").any():
            text += "\n" + team_tables(frame)
        figures = [path] if (path := log_report_figure(client, parents[0], frame, args.out)) else []
        figures += [path] if (path := log_methods_scatter(client, parents[0], frame, args.out)) else []
    print(text)
    for figure in figures:
        print(f"wrote {figure} (also logged to run {parents[0].info.run_id} as report/{figure.name.rpartition('_')[2]})")
    if args.out:
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text)
        table.to_csv(out.with_suffix(".csv"), index=False)
        print(f"wrote {out} and {out.with_suffix('.csv')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
