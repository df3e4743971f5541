"""Ms per fit of `cfg.discriminator` vs sklearn's RandomForestClassifier(n_estimators=100)."""

from __future__ import annotations

import time

from styleshot.bench.harness import interleaved
from styleshot.bench.synthetic import discriminator_windows


def bench_discriminator_fit(cfg, trials: int, windows: int = 8000, separation: float = 6.0) -> dict:
    """Fit time of `cfg.discriminator` vs sklearn's RandomForestClassifier(n_estimators=100) on the
    same `style_windows`, both under `threads` BLAS/OpenMP threads. Value and baseline are ms per fit
    (not rates), so `ratio` = our fit time / the forest's: DESIGN's goal is ratio <= 3."""
    from sklearn.ensemble import RandomForestClassifier
    from threadpoolctl import threadpool_limits

    X, y, make = discriminator_windows(cfg, windows, separation)

    def fit_ms(estimator):
        t = time.perf_counter()
        with threadpool_limits(cfg.threads or None):
            estimator.fit(X, y)
        return (time.perf_counter() - t) * 1e3

    return interleaved("discriminator_fit", lambda: fit_ms(make()),
                       lambda: fit_ms(RandomForestClassifier(n_estimators=100, random_state=0)), trials, "ms/fit",
                       discriminator=cfg.discriminator.name, windows=windows, features=X.shape[1],
                       separation=separation)
