"""Windows/s of the compiled discriminator's `transform` vs sklearn `predict_proba`, one window per call."""

from __future__ import annotations

import time

import torch

from styleshot.bench.harness import interleaved
from styleshot.bench.synthetic import discriminator_windows, style_windows


def bench_discriminator_infer(cfg, trials: int, windows: int = 8000, calls: int = 500,
                              separation: float = 6.0) -> dict:
    """Compiled `transform` vs sklearn `predict_proba`, one window per call (the reward path's B=1),
    windows/s, on `cfg.discriminator` fitted on `style_windows`."""
    from threadpoolctl import threadpool_limits

    from styleshot.discriminator.compiled import compile_discriminator

    X, y, make = discriminator_windows(cfg, windows, separation)
    with threadpool_limits(cfg.threads or None):
        est = make().fit(X, y)
    compiled = compile_discriminator(est)
    held_out = style_windows(calls, X.shape[1], separation=separation, seed=1)[0]
    rows = [held_out[i:i + 1] for i in range(calls)]
    tensors = [torch.as_tensor(row) for row in rows]

    def ours():
        t = time.perf_counter()
        for x in tensors:
            compiled.transform(x)
        return len(tensors) / (time.perf_counter() - t)

    def baseline():
        t = time.perf_counter()
        for x in rows:
            est.predict_proba(x)
        return len(rows) / (time.perf_counter() - t)

    ours(), baseline()  # warm-up
    return interleaved("discriminator_infer", ours, baseline, trials, "windows/s",
                       discriminator=cfg.discriminator.name, windows=windows, features=X.shape[1],
                       classes=len(est.classes_), separation=separation, batch=1,
                       balls=len(getattr(est, "ball_centers_", [])), forest_nodes=compiled.forest.n_nodes,
                       forest_depth=compiled.forest.depth)
