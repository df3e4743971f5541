"""Stage `discriminator`: fit a style discriminator on the expert dataset (paper §3.1, Table 1).

The dataset (found or built through its content key: base policy → experts → rollouts) is split
4.8 : 1 : 1 by trajectory with `pipeline.seed`, so the split belongs to the dataset and is the same
for every discriminator and seed. Each split is cut into 40-step windows (stride 10); features are
standardised with train statistics only; the estimator named by `discriminator.name`, seeded with
the job's seed, is fitted on the train windows. The run logs a classification report per split
(`<split>/accuracy`, `<split>/macro_f1`, `<split>/log_loss`, `<split>/f1_<style>`, ...), the test
confusion matrix, a t-SNE of the test ẑ (Fig. 17), the balls (Fig. 3, granular_ball only) and the
fitted `StyleDiscriminator` folder.

`fit_on="heldout"` fits the *grader* of the fine-tune stage instead (`ensure_grader`): an
estimator of another family than the reward's (`evaluate.grader`, by default `GRADER_FAMILY`),
fitted with its own seed on the val + test windows, which the reward discriminator never saw. Its
quality is held out: a grouped k-fold by trajectory over those windows (`cv/*`), and the train
split, which it never saw (`train/*`). Nothing it was fitted on is scored.
"""

from __future__ import annotations

import copy
import json
import time
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf, open_dict

from styleshot import StyleshotError
from styleshot.config import DiscriminatorConfig, group_option
from styleshot.data import SPLITS, WINDOW_STRIDE, make_windows, read_dataset, split_indices
from styleshot.discriminator import make_discriminator
from styleshot.discriminator import plots
from styleshot.discriminator.model import StyleDiscriminator, window_features
from styleshot.features import Standardizer
from styleshot.stages import collect, pretrain
from styleshot.store import cache, tracking

ARTIFACT = "discriminator"
FIT_SETS = {"train": ("train",), "heldout": ("val", "test")}
EVAL_SEED_OFFSET = 1  # the grader's seed: pipeline.seed + 1
# The grader's family for each reward family: never the reward's own, so their errors are not shared.
GRADER_FAMILY = {"granular_ball": "random_forest", "kmeans_rf": "granular_ball", "random_forest": "granular_ball"}
CV_FOLDS = 5  # the grader's grouped k-fold over the held-out trajectories
DISCRIMINATOR_CONF = Path(__file__).resolve().parents[2] / "conf" / "discriminator"


def content_key(cfg, seed: int, fit_on: str = "train") -> str:
    sub = {"discriminator": OmegaConf.to_container(cfg.discriminator, resolve=True), "seed": seed,
           "split_seed": cfg.pipeline.seed, "stride": WINDOW_STRIDE, "fit_on": fit_on}
    return cache.content_key("discriminator", sub, [collect.content_key(cfg)], cfg.env.name,
                                cfg.profile.name)


def split_features(cfg, dataset_path, fit_on: str = "train", with_ids: bool = False):
    """Per split: standardised window features X [N, F] and labels y [N]; and the standardiser,
    fitted on the splits of `FIT_SETS[fit_on]` only. `with_ids`: also each window's trajectory."""
    data = read_dataset(dataset_path, env=cfg.env.name, styles=list(cfg.env.styles))
    splits = split_indices(data.labels, seed=cfg.pipeline.seed)
    raw, y, ids = {}, {}, {}
    for split in SPLITS:
        try:
            obs, act, y[split], ids[split] = make_windows(data, splits[split], cfg.discriminator.window, WINDOW_STRIDE)
        except StyleshotError as exc:
            raise StyleshotError(f"the {split} split of {dataset_path} has no window: {exc}") from None
        raw[split] = window_features(cfg.env.name, obs, act)
    standardizer = Standardizer().fit(torch.cat([raw[split] for split in FIT_SETS[fit_on]]))
    X = {split: standardizer.transform(raw[split]).numpy() for split in SPLITS}
    y = {split: y[split].numpy() for split in SPLITS}
    return (X, y, standardizer, {s: ids[s].numpy() for s in SPLITS}) if with_ids else (X, y, standardizer)


def split_report(estimator, X: np.ndarray, y: np.ndarray, styles: list[str]) -> dict:
    """sklearn's classification report of `estimator` on (X, y), the log loss and the confusion matrix."""
    return prediction_report(y, estimator.predict(X), estimator.predict_proba(X), styles)


def cross_validated_report(make, X: np.ndarray, y: np.ndarray, groups: np.ndarray, styles: list[str]) -> dict:
    """The report of out-of-fold predictions: `CV_FOLDS` grouped folds (a trajectory's windows stay
    in one fold), each predicted by a fresh `make()` fitted on the other folds."""
    from sklearn.model_selection import GroupKFold

    pred, proba = np.zeros(len(y), dtype=np.int64), np.zeros((len(y), len(styles)))
    for fit, held in GroupKFold(n_splits=min(CV_FOLDS, len(np.unique(groups)))).split(X, y, groups):
        estimator = make().fit(X[fit], y[fit])
        pred[held] = estimator.predict(X[held])
        proba[np.ix_(held, estimator.classes_)] = estimator.predict_proba(X[held])
    return prediction_report(y, pred, proba, styles)


def prediction_report(y: np.ndarray, pred: np.ndarray, proba: np.ndarray, styles: list[str]) -> dict:
    """sklearn's classification report (as a dict), the log loss and the confusion matrix."""
    from sklearn.metrics import classification_report, confusion_matrix, log_loss

    labels = list(range(len(styles)))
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
    """Fit, report, plot and log one discriminator; returns its folder and the held-out reports
    (the reward's: train, val and test; the grader's: the reward's train split and its k-fold)."""
    dataset_path = dataset_path or collect.ensure(cfg)
    tracking.log_dataset_input(dataset_path, "training", run, name=f"dataset-{collect.content_key(cfg)[:8]}")  # lineage
    X, y, standardizer, ids = split_features(cfg, dataset_path, fit_on, with_ids=True)
    styles, name = list(cfg.env.styles), cfg.discriminator.name
    make = lambda: make_discriminator(name, random_state=seed, **OmegaConf.to_container(cfg.discriminator.params))  # noqa: E731
    estimator = make()
    fit_X = np.concatenate([X[split] for split in FIT_SETS[fit_on]])
    fit_y = np.concatenate([y[split] for split in FIT_SETS[fit_on]])
    start = time.perf_counter()
    try:
        estimator.fit(fit_X, fit_y)
    except ValueError as exc:
        raise StyleshotError(f"discriminator={name} could not be fitted on {dataset_path}: {exc}") from None
    fit_seconds = time.perf_counter() - start
    run.log_params({"discriminator.fit_seed": seed, "discriminator.fit_on": fit_on})
    if fit_on == "train":
        reports = {split: split_report(estimator, X[split], y[split], styles) for split in SPLITS}
        held_out, shown = "test", "test"  # the split the plots and the saved model's summary use
    else:  # the grader: never scored on the windows it was fitted on
        fit_ids = np.concatenate([ids[split] for split in FIT_SETS[fit_on]])
        reports = {"train": split_report(estimator, X["train"], y["train"], styles),
                   "cv": cross_validated_report(make, fit_X, fit_y, fit_ids, styles)}
        held_out, shown = "cv", "train"

    metrics = {"fit_seconds": fit_seconds, "fit/windows": len(fit_y),
               **{f"{s}/windows": len(y[s]) for s in SPLITS if s in reports}}
    if hasattr(estimator, "ball_centers_"):
        metrics["n_balls"] = len(estimator.ball_centers_)
    for split, report in reports.items():
        metrics |= report_metrics(split, report, styles)
    run.log_metrics(metrics, step=0)

    model = StyleDiscriminator(estimator, standardizer, cfg.env.name, styles, cfg.discriminator.window, name,
                               meta={"content_key": content_key(cfg, seed, fit_on), "seed": seed, "fit_on": fit_on,
                                     "dataset_key": collect.content_key(cfg),
                                     f"{held_out}_macro_f1": reports[held_out]["macro avg"]["f1-score"]})
    folder = model.save(out_dir / ARTIFACT)
    report_dir, plot_dir = out_dir / "report", out_dir / "plots"
    report_dir.mkdir(parents=True, exist_ok=True)
    plot_dir.mkdir(parents=True, exist_ok=True)
    for split, report in reports.items():
        (report_dir / f"{split}.json").write_text(json.dumps(report, indent=1))
    (report_dir / "report.md").write_text(report_markdown(reports, styles, name))
    plots.confusion_matrix_png(np.array(reports[held_out]["confusion_matrix"]), styles,
                               f"{name}: {held_out} windows", plot_dir / f"confusion_matrix_{held_out}.png")
    plots.tsne_png(estimator.transform(X[shown]), y[shown], styles, seed, plot_dir / f"tsne_{shown}.png")
    if hasattr(estimator, "ball_centers_"):
        plots.balls_png(fit_X, fit_y, estimator.ball_centers_, estimator.ball_radii_,
                        estimator.ball_labels_, styles, plot_dir / "balls.png")
    run.log_artifacts(folder, ARTIFACT)
    run.log_artifacts(report_dir, "report")
    run.log_artifacts(plot_dir, "plots")
    return {"folder": folder, "reports": reports, "metrics": metrics}


def grader_cfg(cfg):
    """`cfg` with the grader as its discriminator: `evaluate.grader`, or `GRADER_FAMILY`'s choice."""
    name = cfg.evaluate.grader or GRADER_FAMILY[cfg.discriminator.name]
    out = copy.deepcopy(cfg)
    with open_dict(out):
        out.discriminator = group_option("discriminator", name, DiscriminatorConfig)
    return out


def ensure_grader(cfg) -> StyleDiscriminator:
    """The fine-tune's grader: another family than the reward's, fitted on the held-out trajectories."""
    return ensure(grader_cfg(cfg), fit_on="heldout")


def ensure(cfg, seed: int | None = None, fit_on: str = "train") -> StyleDiscriminator:
    """The discriminator of `cfg` fitted on `fit_on` with `seed` (default `pipeline.seed`, or
    `pipeline.seed + 1` for the grader): reused by content key, fitted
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


def check_grader(cfg) -> None:
    """`evaluate.grader`: a discriminator option of another family than the reward's."""
    grader, options = cfg.evaluate.grader, sorted(p.stem for p in DISCRIMINATOR_CONF.glob("*.yaml"))
    if grader is None:
        return
    if grader not in options:
        raise StyleshotError(f"Unknown evaluate.grader '{grader}': expected one of {', '.join(options)}.")
    if grader == cfg.discriminator.name:
        others = ", ".join(o for o in options if o != grader)
        raise StyleshotError(f"evaluate.grader={grader} is the reward's own family: grade with another ({others}).")
