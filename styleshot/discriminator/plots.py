"""The discriminator's figures: confusion matrix, t-SNE of style embeddings (Fig. 17), balls (Fig. 3)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from styleshot.media.plots import save_figure  # noqa: E402

MAX_TSNE_POINTS = 2000



def confusion_matrix_png(matrix: np.ndarray, styles: list[str], title: str, path: Path) -> Path:
    """Row-normalised confusion matrix (rows: true style), with the counts in each cell."""
    fig, ax = plt.subplots(figsize=(4.8, 4.2))
    rates = matrix / np.maximum(matrix.sum(axis=1, keepdims=True), 1)
    ax.imshow(rates, cmap="Blues", vmin=0, vmax=1)
    for i in range(len(styles)):
        for j in range(len(styles)):
            ax.text(j, i, f"{matrix[i, j]}", ha="center", va="center", color="white" if rates[i, j] > 0.5 else "black")
    ax.set_xticks(range(len(styles)), styles, rotation=30)
    ax.set_yticks(range(len(styles)), styles)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    ax.set_title(title)
    return save_figure(fig, path)


def tsne_png(embeddings: np.ndarray, labels: np.ndarray, styles: list[str], seed: int, path: Path) -> Path:
    """2-D t-SNE of style embeddings (ẑ), one colour per true style (a seeded subsample if large)."""
    from sklearn.manifold import TSNE

    rng = np.random.default_rng(seed)
    if len(embeddings) > MAX_TSNE_POINTS:
        keep = rng.choice(len(embeddings), MAX_TSNE_POINTS, replace=False)
        embeddings, labels = embeddings[keep], labels[keep]
    perplexity = float(min(30.0, max(1.0, (len(embeddings) - 1) / 3)))
    xy = TSNE(2, perplexity=perplexity, init="pca", random_state=seed).fit_transform(
        embeddings + rng.normal(0, 1e-6, embeddings.shape))  # jitter: forests give tied vectors
    fig, ax = plt.subplots(figsize=(5, 4.5))
    for k, style in enumerate(styles):
        ax.scatter(*xy[labels == k].T, s=6, alpha=0.7, label=style)
    ax.legend(markerscale=3)
    ax.set_title("t-SNE of style embeddings (test windows)")
    return save_figure(fig, path)


def balls_png(features: np.ndarray, labels: np.ndarray, centers: np.ndarray, radii: np.ndarray,
              ball_labels: np.ndarray, styles: list[str], path: Path) -> Path:
    """The balls in the train features' top-2 PCA plane.

    An orthogonal projection maps a ball onto a disk of the same radius, so each circle is its
    ball's exact shadow (overlapping shadows need not mean overlapping balls).
    """
    from sklearn.decomposition import PCA

    pca = PCA(2).fit(features)
    pts, cts = pca.transform(features), pca.transform(centers)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig, ax = plt.subplots(figsize=(5.5, 5))
    for k, style in enumerate(styles):
        ax.scatter(*pts[labels == k].T, s=2, alpha=0.15, color=colours[k % len(colours)])
        ax.scatter([], [], color=colours[k % len(colours)], label=style)
    for c, r, lab in zip(cts, radii, ball_labels):
        ax.add_patch(plt.Circle(c, r, fill=False, lw=0.8, color=colours[lab % len(colours)]))
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.legend()
    ax.set_title(f"{len(centers)} granular balls (PCA plane of the train windows)")
    return save_figure(fig, path)
