"""Stage `discriminator`: fit a style discriminator on the expert dataset (paper §3.1, Table 1).

The dataset (found or built through its content key: base policy → experts → rollouts) is split
4.8 : 1 : 1 by trajectory with `pipeline.seed`, so the split belongs to the dataset and is the same
for every discriminator and seed. Each split is cut into 40-step windows (stride 10); features are
standardised with train statistics only; the estimator named by `discriminator.name`, seeded with
the job's seed, is fitted on the train windows. The run logs a classification report per split
(`<split>/accuracy`, `<split>/macro_f1`, `<split>/log_loss`, `<split>/f1_<style>`, ...), the test
confusion matrix, a t-SNE of the test ẑ (Fig. 17), the balls (Fig. 3, granular_ball only) and the
fitted `StyleDiscriminator` folder.

`fit_on="heldout"` fits the *evaluation* discriminator of the fine-tune stage instead: the same
recipe on the val + test windows (which the reward discriminator never saw), with its own seed; its
held-out split is then `train`.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf

from styleshot import StyleshotError, cache, tracking
from styleshot.data import SPLITS, WINDOW_STRIDE, make_windows, read_dataset, split_indices
from styleshot.discriminator import make_discriminator
from styleshot.discriminator import plots
from styleshot.discriminator.model import StyleDiscriminator, window_features
from styleshot.features import Standardizer
from styleshot.stages import collect, pretrain

ARTIFACT = "discriminator"
FIT_SETS = {"train": ("train",), "heldout": ("val", "test")}
EVAL_SEED_OFFSET = 1  # the evaluation discriminator's seed: pipeline.seed + 1


def content_key(cfg, seed: int, fit_on: str = "train") -> str:
    sub = {"discriminator": OmegaConf.to_container(cfg.discriminator, resolve=True), "seed": seed,
           "split_seed": cfg.pipeline.seed, "stride": WINDOW_STRIDE, "fit_on": fit_on}
    return cache.content_key("discriminator", sub, [collect.content_key(cfg)], cfg.env.name,
                                cfg.profile.name)


def split_features(cfg, dataset_path, fit_on: str = "train") -> tuple[dict, dict, Standardizer]:
    """Per split: standardised window features X [N, F] and labels y [N]; and the standardiser,
    fitted on the splits of `FIT_SETS[fit_on]` only."""
    data = read_dataset(dataset_path, env=cfg.env.name, styles=list(cfg.env.styles))
    splits = split_indices(data.labels, seed=cfg.pipeline.seed)
    raw, y = {}, {}
    for split in SPLITS:
        try:
            obs, act, y[split], _ = make_windows(data, splits[split], cfg.discriminator.window, WINDOW_STRIDE)
        except StyleshotError as exc:
            raise StyleshotError(f"the {split} split of {dataset_path} has no window: {exc}") from None
        raw[split] = window_features(cfg.env.name, obs, act)
    standardizer = Standardizer().fit(torch.cat([raw[split] for split in FIT_SETS[fit_on]]))
    X = {split: standardizer.transform(raw[split]).numpy() for split in SPLITS}
    return X, {split: y[split].numpy() for split in SPLITS}, standardizer


def split_report(estimator, X: np.ndarray, y: np.ndarray, styles: list[str]) -> dict:
    """sklearn's classification report (as a dict), the log loss and the confusion matrix."""
    from sklearn.metrics import classification_report, confusion_matrix, log_loss

    labels = list(range(len(styles)))
    pred, proba = estimator.predict(X), estimator.predict_proba(X)
    report = classification_report(y, pred, labels=labels, target_names=styles, output_dict=True, zero_division=0)
    report["log_loss"] = float(log_loss(y, proba, labels=labels))
    report["confusion_matrix"] = confusion_matrix(y, pred, labels=labels).tolist()
    return report


def report_metrics(split: str, report: dict, styles: list[str]) -> dict:
    """Flat MLflow metrics of one split's report: accuracy, log loss, averages and per-style rows."""
    out = {f"{split}/accuracy": report["accuracy"], f"{split}/log_loss": report["log_loss"]}
    for avg, prefix in (("macro avg", "macro"), ("weighted avg", "weighted")):
        for stat in ("precision", "recall", "f1-score"):
            out[f"{split}/{prefix}_{stat.removesuffix('-score')}"] = report[avg][stat]
    out[f"{split}/support"] = report["macro avg"]["support"]
    for style in styles:
        for stat in ("precision", "recall", "f1-score", "support"):
            out[f"{split}/{stat.removesuffix('-score')}_{style}"] = report[style][stat]
    return out


def report_markdown(reports: dict, styles: list[str], name: str) -> str:
    lines = [f"# {name}: classification report per split (40-step windows)", ""]
    for split, rep in reports.items():
        lines += [f"## {split} (log loss {rep['log_loss']:.4f})", "",
                  "| label | precision | recall | f1-score | support |", "|---|---|---|---|---|"]
        for row in [*styles, "macro avg", "weighted avg"]:
            r = rep[row]
            lines.append(f"| {row} | {r['precision']:.3f} | {r['recall']:.3f} | {r['f1-score']:.3f} | {int(r['support'])} |")
        lines += [f"| accuracy | | | {rep['accuracy']:.3f} | {int(rep['macro avg']['support'])} |", ""]
    return "\n".join(lines)


def build(cfg, run, out_dir: Path, seed: int, dataset_path=None, fit_on: str = "train") -> dict:
    """Fit, report, plot and log one discriminator; returns its folder and the per-split reports."""
    dataset_path = dataset_path or collect.ensure(cfg)
    X, y, standardizer = split_features(cfg, dataset_path, fit_on)
    styles, name = list(cfg.env.styles), cfg.discriminator.name
    estimator = make_discriminator(name, random_state=seed, **OmegaConf.to_container(cfg.discriminator.params))
    fit_X = np.concatenate([X[split] for split in FIT_SETS[fit_on]])
    fit_y = np.concatenate([y[split] for split in FIT_SETS[fit_on]])
    start = time.perf_counter()
    try:
        estimator.fit(fit_X, fit_y)
    except ValueError as exc:
        raise StyleshotError(f"discriminator={name} could not be fitted on {dataset_path}: {exc}") from None
    fit_seconds = time.perf_counter() - start
    run.log_params({"discriminator.fit_seed": seed, "discriminator.fit_on": fit_on})
    reports = {split: split_report(estimator, X[split], y[split], styles) for split in SPLITS}

    metrics = {"fit_seconds": fit_seconds, **{f"{s}/windows": len(y[s]) for s in SPLITS}}
    if hasattr(estimator, "ball_centers_"):
        metrics["n_balls"] = len(estimator.ball_centers_)
    for split in SPLITS:
        metrics |= report_metrics(split, reports[split], styles)
    run.log_metrics(metrics, step=0)

    model = StyleDiscriminator(estimator, standardizer, cfg.env.name, styles, cfg.discriminator.window, name,
                               meta={"content_key": content_key(cfg, seed, fit_on), "seed": seed, "fit_on": fit_on,
                                     "dataset_key": collect.content_key(cfg),
                                     "test_macro_f1": reports["test"]["macro avg"]["f1-score"]})
    folder = model.save(out_dir / ARTIFACT)
    report_dir, plot_dir = out_dir / "report", out_dir / "plots"
    report_dir.mkdir(parents=True, exist_ok=True)
    plot_dir.mkdir(parents=True, exist_ok=True)
    for split in SPLITS:
        (report_dir / f"{split}.json").write_text(json.dumps(reports[split], indent=1))
    (report_dir / "report.md").write_text(report_markdown(reports, styles, name))
    plots.confusion_matrix_png(np.array(reports["test"]["confusion_matrix"]), styles,
                               f"{name}: test windows", plot_dir / "confusion_matrix_test.png")
    plots.tsne_png(estimator.transform(X["test"]), y["test"], styles, seed, plot_dir / "tsne_test.png")
    if hasattr(estimator, "ball_centers_"):
        plots.balls_png(fit_X, fit_y, estimator.ball_centers_, estimator.ball_radii_,
                        estimator.ball_labels_, styles, plot_dir / "balls.png")
    run.log_artifacts(folder, ARTIFACT)
    run.log_artifacts(report_dir, "report")
    run.log_artifacts(plot_dir, "plots")
    return {"folder": folder, "reports": reports, "metrics": metrics}


def ensure(cfg, seed: int | None = None, fit_on: str = "train") -> StyleDiscriminator:
    """The discriminator of `cfg` fitted on `fit_on` with `seed` (default `pipeline.seed`, or
    `pipeline.seed + 1` for the held-out evaluation discriminator): reused by content key, fitted
    (building its dataset first) if missing."""
    pre = pretrain.prerequisite_cfg(cfg)
    if seed is None:
        seed = pre.seed + (EVAL_SEED_OFFSET if fit_on == "heldout" else 0)
    folder = cache.ensure(pre, "discriminator", content_key(pre, seed, fit_on), ARTIFACT,
                          lambda run, out_dir: build(pre, run, out_dir, seed, fit_on=fit_on)["folder"],
                          describe={"discriminator.family": cfg.discriminator.name, "discriminator.fit_on": fit_on})
    return StyleDiscriminator.load(folder, env=cfg.env.name, styles=list(cfg.env.styles))


def run(cfg) -> dict:
    """The `stage=discriminator` job: fit `discriminator.name` with the job's seed and log its report."""
    if cfg.env.name == "hopper" and cfg.algo.name != "sac":
        raise StyleshotError(f"stage=discriminator needs the SAC experts' dataset: use algo=sac, not algo={cfg.algo.name}.")
    dataset_path = collect.ensure(cfg)
    with tracking.start_run(cfg, "discriminator", content_key=content_key(cfg, cfg.seed)) as run:
        result = build(cfg, run, pretrain.output_dir(), cfg.seed, dataset_path)
    test = result["reports"]["test"]
    print(report_markdown({"test": test}, list(cfg.env.styles), cfg.discriminator.name))
    return result
