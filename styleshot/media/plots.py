"""Fine-tune figures: reward dynamics over training (paper Fig. 16), the style vector of a policy
against its target, and per-style returns of Original RL against the fine-tunes (Figs. 4 and 5)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def save_figure(fig, path: Path) -> Path:
    """Lay out, write at 110 dpi and close `fig`."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def smooth(values: np.ndarray, width: int = 10) -> np.ndarray:
    """Trailing moving average over up to `width` points (the first points average what there is)."""
    sums = np.cumsum(np.insert(values, 0, 0.0))
    counts = np.minimum(np.arange(1, len(values) + 1), width)
    return (sums[1:] - sums[np.maximum(np.arange(1, len(values) + 1) - width, 0)]) / counts


def training_rewards_png(history: dict[str, list[tuple[int, float]]], path: Path, title: str) -> Path:
    """Fig. 16 for one run: (a) composite, env and weighted style reward per step with s_w on a second
    axis, (b) the env reward alone; x is collected frames. `history` maps `train/<name>` to (step, value).
    Each batch's value is drawn faintly, its 10-batch moving average solid."""
    fig, (ax, ax_env) = plt.subplots(1, 2, figsize=(10, 3.6))
    weight = dict(history.get("train/style_weight", []))
    for key, label in (("train/total_reward", "composite"), ("train/env_reward", "env"), ("train/style_reward", "s_w · style")):
        points = history.get(key, [])
        if points:
            steps = np.array([s for s, _ in points])
            values = np.array([v for _, v in points])
            if key == "train/style_reward":
                values = values * np.array([weight.get(s, 1.0) for s in steps])
            line, = ax.plot(steps, smooth(values), label=label, lw=1.4)
            ax.plot(steps, values, color=line.get_color(), lw=0.6, alpha=0.3)
    if weight:
        twin = ax.twinx()
        twin.plot(list(weight), list(weight.values()), color="grey", ls="--", lw=1, label="s_w")
        twin.set_ylabel("style weight s_w")
        twin.set_ylim(0, 1.05 * max(1.0, max(weight.values())))
    ax.set_xlabel("frames")
    ax.set_ylabel("reward per step")
    ax.set_title(f"(a) composite reward, {title}")
    ax.legend(loc="lower right", fontsize=8)
    env = history.get("train/env_reward", [])
    if env:
        values = np.array([v for _, v in env])
        ax_env.plot([s for s, _ in env], values, color="tab:orange", lw=0.6, alpha=0.3)
        ax_env.plot([s for s, _ in env], smooth(values), color="tab:orange", lw=1.4)
    ax_env.set_xlabel("frames")
    ax_env.set_ylabel("env reward per step")
    ax_env.set_title("(b) environment reward")
    return save_figure(fig, path)


def style_vector_png(vectors: dict[str, np.ndarray], styles: list[str], path: Path, title: str) -> Path:
    """Grouped bars of ẑ per style dimension, one bar per policy (and the target on the simplex)."""
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    width = 0.8 / max(len(vectors), 1)
    for k, (name, vec) in enumerate(vectors.items()):
        ax.bar(np.arange(len(styles)) + (k - (len(vectors) - 1) / 2) * width, vec, width, label=name)
    ax.set_xticks(range(len(styles)), styles)
    ax.set_ylabel("mean ẑ")
    ax.set_ylim(0, 1)
    ax.set_title(title)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def return_bars_png(rows: list[dict], path: Path, title: str, ylabel: str = "average episode return") -> Path:
    """Figs. 4/5: per target style, mean ± std episode return over seeds of each method.

    `rows`: [{"label": style, "Original RL": [returns], "Fine-tune RL": [returns]}, ...]."""
    methods = [m for m in rows[0] if m != "label"] if rows else []
    fig, ax = plt.subplots(figsize=(max(5.5, 1.4 * len(rows) + 2), 3.8))
    width = 0.8 / max(len(methods), 1)
    for k, method in enumerate(methods):
        means = [np.mean(r[method]) if r[method] else np.nan for r in rows]
        stds = [np.std(r[method], ddof=1) if len(r[method]) > 1 else 0.0 for r in rows]  # as the tables
        ax.bar(np.arange(len(rows)) + (k - (len(methods) - 1) / 2) * width, means, width, yerr=stds, capsize=3, label=method)
    ax.set_xticks(range(len(rows)), [r["label"] for r in rows], rotation=20)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def method_scatter_png(points: dict[str, tuple[list[float], list[float]]], path: Path, title: str, xlabel: str,
                       ylabel: str) -> Path:
    """One point per run, a colour per method ({method: (x values, y values)}), the task's 0.9 floor dotted."""
    fig, ax = plt.subplots(figsize=(5.2, 4.4))
    for method, (x, y) in points.items():
        ax.scatter(x, y, s=22, alpha=0.8, label=method)
    ax.axvline(0.9, color="grey", lw=1, ls=":", label="0.9 × the base's return")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def scatter_png(x: list[float], y: list[float], path: Path, title: str, xlabel: str, ylabel: str) -> Path:
    """Fig. 6: one point per target (x: the rival's value, y: the fine-tune's), with the diagonal y = x."""
    fig, ax = plt.subplots(figsize=(4.6, 4.4))
    ax.scatter(x, y, s=18, alpha=0.8)
    low, high = min([*x, *y, 0.0]), max([*x, *y, 1.0])
    ax.plot([low, high], [low, high], color="grey", lw=1, ls="--", label="y = x")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    return save_figure(fig, path)
