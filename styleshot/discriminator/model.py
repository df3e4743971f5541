"""A fitted style discriminator with everything needed to apply it to raw behaviour.

`StyleDiscriminator` = the env's window features → the `Standardizer` fitted on the train split →
a fitted estimator → ẑ on the simplex. The reward path, demos and evaluation all go through it, so
the offline dataset and the online reward share one feature distribution. It is saved as a folder
without pickle: `model.skops` (the estimator) and `meta.json` (env, styles, window, feature names,
standardizer statistics, estimator name and the training split's figures).
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from torch import Tensor

from styleshot import StyleshotError
from styleshot.atomic import atomic_path
from styleshot.discriminator.baselines import DISCRIMINATORS
from styleshot.features import (HOPPER_FEATURE_NAMES, Standardizer, hopper_features, overcooked_feature_names,
                                overcooked_features)

# env -> (window features, a function giving their column names)
FEATURES: dict[str, tuple[Callable[[Tensor, Tensor], Tensor], Callable[[], Any]]] = {
    "hopper": (hopper_features, lambda: HOPPER_FEATURE_NAMES),
    "overcooked": (overcooked_features, overcooked_feature_names),
    "point": (lambda obs, act: _point()[0](obs, act), lambda: _point()[1]),
}


def _point():
    from styleshot.envs.point import POINT_FEATURE_NAMES, point_features

    return point_features, POINT_FEATURE_NAMES
MODEL_FILE, META_FILE = "model.skops", "meta.json"


def window_features(env: str, obs: Tensor, act: Tensor) -> Tensor:
    """Raw (unstandardised) features [N, F] of windows obs [N, L, *] and act [N, L, *] of `env`."""
    if env not in FEATURES:
        raise StyleshotError(f"No style features for env={env}: expected one of {', '.join(FEATURES)}.")
    return FEATURES[env][0](obs, act)


@dataclass
class StyleDiscriminator:
    """Features → standardiser → estimator; `style_vectors` gives ẑ, one column per style in order."""

    estimator: Any
    standardizer: Standardizer
    env: str
    styles: list[str]
    window: int
    name: str
    meta: dict = field(default_factory=dict)
    _compiled: Any = field(default=None, repr=False, compare=False)

    def features(self, obs: Tensor, act: Tensor) -> np.ndarray:
        """Standardised features [N, F] (float32 numpy) of windows obs [N, L, *], act [N, L, *]."""
        return self.standardizer.transform(window_features(self.env, obs, act)).numpy()

    def style_vectors(self, obs: Tensor, act: Tensor) -> np.ndarray:
        """ẑ [N, n_styles] of each window."""
        return self.estimator.transform(self.features(obs, act))

    def embed(self, obs: Tensor, act: Tensor) -> Tensor:
        """ẑ [N, n_styles] as a float32 tensor through the compiled discriminator (the reward path)."""
        if self._compiled is None:
            from styleshot.discriminator.compiled import compile_discriminator

            self._compiled = compile_discriminator(self.estimator)
        with torch.no_grad():
            return self._compiled.transform(self.standardizer.transform(window_features(self.env, obs, act)))

    def save(self, directory: str | Path) -> Path:
        """Write `model.skops` and `meta.json` into `directory` (each atomically)."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        self.estimator.save(directory / MODEL_FILE)
        meta = {**self.meta, "env": self.env, "styles": list(self.styles), "window": self.window,
                "name": self.name, "feature_names": list(FEATURES[self.env][1]()),
                "standardizer": {"mean": self.standardizer.mean.tolist(), "std": self.standardizer.std.tolist(),
                                 "eps": self.standardizer.eps}}
        with atomic_path(directory / META_FILE) as tmp:
            Path(tmp).write_text(json.dumps(meta, indent=1))
        return directory

    @classmethod
    def load(cls, directory: str | Path, env: str | None = None, styles: list[str] | None = None) -> "StyleDiscriminator":
        """Read a saved discriminator; `env` / `styles`, when given, must be the ones it was trained on."""
        directory = Path(directory)
        meta_path, model_path = directory / META_FILE, directory / MODEL_FILE
        if not meta_path.is_file() or not model_path.is_file():
            raise StyleshotError(f"{directory} is not a saved style discriminator: expected {META_FILE} and {MODEL_FILE} in it.")
        try:
            meta = json.loads(meta_path.read_text())
            name = meta["name"]
            estimator = DISCRIMINATORS[name].load(model_path)
            standardizer = Standardizer.from_state_dict(meta["standardizer"])
        except (KeyError, ValueError, TypeError, OSError, zipfile.BadZipFile) as exc:
            raise StyleshotError(f"The style discriminator in {directory} is truncated, corrupt or from another version "
                                 f"({type(exc).__name__}: {exc}).") from None
        if env is not None and meta["env"] != env:
            raise StyleshotError(f"The style discriminator in {directory} was trained on env={meta['env']}, not env={env}.")
        if styles is not None and list(meta["styles"]) != list(styles):
            raise StyleshotError(f"The style discriminator in {directory} was trained on the styles {meta['styles']}, "
                                 f"not on this env's styles {list(styles)}.")
        rest = {k: v for k, v in meta.items() if k not in ("env", "styles", "window", "name", "standardizer", "feature_names")}
        return cls(estimator, standardizer, meta["env"], list(meta["styles"]), int(meta["window"]), name, rest)
