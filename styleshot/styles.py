"""Target styles → z_target: a mix, a name, a vector, one of the unseen random vectors, or ONE demonstration.

A demonstration (`style.demo=PATH`, paper §3.1, Alg. 2) is a file of one of two formats:

* ``.h5`` — the trajectory format of `styleshot.data` holding exactly ONE trajectory; its root
  ``styles`` attribute is the demo's own label (``["unknown"]`` when unlabelled), not the env's;
* ``.npz`` — arrays ``observations`` [T, obs_dim] and ``actions`` [T, act_dim].

Hopper: obs_dim 11, act_dim 3. Overcooked: player 0's `info["record"]` per step (obs_dim 36,
`styleshot.envs.overcooked.RECORD_FIELDS`) and its action index (act_dim 1). Its z_target is the mean
ẑ over its 40-step windows (stride 1), L2-normalised, so the target and the online ẑ of the style
reward come from one feature distribution. Alg. 2's whole-trajectory view (the demo resized to 200
steps) is logged beside it as `demo/alg2/*`, never mixed with it. `python -m styleshot.demo` records
and shows demos.

Every target is L2-normalised before use (paper 3.1: ||z_target||_2 = 1); the config keeps the raw
vector (`style.vector`), so `--cfg job style=mix_0011` shows [0, 0, 1, 1]. Singles and named styles
put 0.95 on the target and 0.05 elsewhere (App. D); pairs are the sum of two one-hots (4.4).
"""

from __future__ import annotations

import math
import zipfile
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from styleshot import StyleshotError

SINGLE_ON, SINGLE_OFF = 0.95, 0.05


def single_style_vector(name: str, styles: Sequence[str]) -> list[float]:
    """The 0.95/0.05 vector of one named style, or a clear error naming the valid ones."""
    styles = list(styles)
    if name not in styles:
        raise StyleshotError(
            f"Unknown style '{name}' for this env: expected one of {', '.join(styles)}."
        )
    return [SINGLE_ON if s == name else SINGLE_OFF for s in styles]


def named_style_vector_or_none(name: str, *, _root_) -> Optional[list[float]]:
    """OmegaConf resolver: the vector if `name` is one of `env.styles`, else None (checked at run time)."""
    try:
        return single_style_vector(name, _root_.env.styles)
    except StyleshotError:
        return None


def normalise(vector: Sequence[float], styles: Sequence[str], what: str = "style.vector") -> np.ndarray:
    """Validate length, finiteness and sign of a raw target, and return it L2-normalised."""
    styles = list(styles)
    try:
        v = np.asarray(list(vector), dtype=np.float64)
    except (TypeError, ValueError):
        raise StyleshotError(f"{what} must be a list of numbers, got {vector!r}.") from None
    if v.ndim != 1 or v.shape[0] != len(styles):
        raise StyleshotError(
            f"{what} has {v.size} entries but this env has {len(styles)} styles "
            f"({', '.join(styles)}): give one number per style."
        )
    if not np.all(np.isfinite(v)) or np.any(v < 0):
        raise StyleshotError(f"{what} must hold finite, non-negative numbers, got {list(vector)}.")
    norm = float(np.linalg.norm(v))
    if norm == 0.0 or not math.isfinite(norm):
        raise StyleshotError(f"{what} is all zeros: at least one style must have a positive weight.")
    return v / norm


def resolve_target(style_cfg, styles: Sequence[str]) -> np.ndarray:
    """z_target (unit L2 norm) for a `style` config node, resolved against the env's styles."""
    kind = style_cfg.kind
    if kind == "named":
        return normalise(single_style_vector(style_cfg.name, styles), styles)
    if kind == "mix":
        pattern = style_cfg.name.removeprefix("mix_")
        if len(pattern) != len(styles):
            raise StyleshotError(
                f"style={style_cfg.name} has {len(pattern)} digits but this env has {len(styles)} "
                f"styles ({', '.join(styles)})."
            )
        return normalise(style_cfg.vector, styles)
    if kind == "vector":
        if style_cfg.vector is None:
            raise StyleshotError("style=vector needs style.vector=[...], one number per env style.")
        return normalise(style_cfg.vector, styles)
    if kind in ("demo", "random"):
        raise StyleshotError(f"style={kind} targets are made by the fine-tune stage (styleshot.stages.finetune).")
    raise StyleshotError(f"Unknown style kind '{kind}': expected mix, named, vector, demo or random.")


def target_vector(cfg, model) -> tuple[np.ndarray, dict]:
    """z_target (unit L2 norm) and what to log about it; a demo's is inferred by `model`."""
    if cfg.style.kind == "demo":
        return infer_target(cfg.style.demo, model, cfg.env)
    if cfg.style.kind == "random":
        rng = np.random.default_rng(cfg.pipeline.seed)
        vectors = rng.random((cfg.style.count, len(cfg.env.styles)))
        if not 0 <= cfg.style.index < cfg.style.count:
            raise StyleshotError(f"style.index must lie in [0, {cfg.style.count}), got {cfg.style.index}.")
        v = vectors[cfg.style.index]
        return v / np.linalg.norm(v), {}
    return resolve_target(cfg.style, cfg.env.styles), {}


def demo_dims(env_cfg) -> tuple[int, int]:
    """(obs_dim, act_dim) of a demo on this env."""
    if env_cfg.name == "overcooked":
        from styleshot.envs.overcooked import RECORD_FIELDS

        return len(RECORD_FIELDS), 1
    from styleshot.features import ACT_DIM, OBS_DIM

    return OBS_DIM, ACT_DIM


def read_demo(path, env_cfg, window: int) -> tuple[np.ndarray, np.ndarray]:
    """observations [T, obs_dim] and actions [T, act_dim] of ONE demo, checked against the env."""
    from styleshot.data import read_dataset  # here, not at the top: config registers this module at start-up

    obs_dim, act_dim = demo_dims(env_cfg)

    path = Path(str(path))
    if not path.is_file():
        raise StyleshotError(f"Demo file {path} does not exist: expected a .h5 or .npz demonstration.")
    if path.suffix == ".npz":
        try:
            with np.load(path) as f:
                obs, act = np.asarray(f["observations"], np.float32), np.asarray(f["actions"], np.float32)
        except (KeyError, ValueError, OSError, zipfile.BadZipFile, EOFError) as exc:  # a truncated file is a BadZipFile
            raise StyleshotError(f"Demo file {path} is not an .npz with `observations` and `actions` ({exc}).") from None
    else:
        data = read_dataset(path, env=env_cfg.name)
        if len(data.trajectories) != 1:
            raise StyleshotError(f"Demo file {path} holds {len(data.trajectories)} trajectories: a demo is ONE trajectory.")
        obs, act = data.trajectories[0].observations, data.trajectories[0].actions
    if obs.ndim != 2 or act.ndim != 2 or len(obs) != len(act):
        raise StyleshotError(f"Demo file {path} needs observations [T, {obs_dim}] and actions [T, {act_dim}] of one "
                             f"length, got {list(obs.shape)} and {list(act.shape)}.")
    if len(obs) == 0:
        raise StyleshotError(f"Demo file {path} is empty: it has no steps.")
    if obs.shape[1] != obs_dim or act.shape[1] != act_dim:
        raise StyleshotError(f"Demo file {path} has {obs.shape[1]}-d observations and {act.shape[1]}-d actions, but "
                             f"env={env_cfg.name} has {obs_dim} and {act_dim}: it was recorded on another env.")
    if not (np.isfinite(obs).all() and np.isfinite(act).all()):
        raise StyleshotError(f"Demo file {path} contains NaN or inf values.")
    if len(obs) < window:
        raise StyleshotError(f"Demo file {path} has {len(obs)} steps, shorter than the {window}-step style window.")
    return obs, act


def infer_target(path, model, env_cfg) -> tuple[np.ndarray, dict]:
    """z_target of the demo at `path` (unit L2 norm), and its logged figures (ẑ, confidence, Alg. 2)."""
    import torch

    from styleshot.data import RESIZE_LENGTH, resize_trajectory
    from styleshot.features import sliding_windows

    obs, act = read_demo(path, env_cfg, model.window)
    o, a = torch.from_numpy(obs), torch.from_numpy(act)
    z = model.embed(sliding_windows(o, model.window), sliding_windows(a, model.window))
    mean = z.mean(dim=0)
    top = int(mean.argmax())
    info = {f"demo/style_vector_{s}": mean[k].item() for k, s in enumerate(model.styles)}
    info["demo/confidence"] = mean[top].item()  # the mean ẑ's largest component
    info["demo/agreement"] = (z.argmax(-1) == top).float().mean().item()  # windows voting for it
    info["demo/windows"] = float(len(z))
    whole_obs, whole_act = resize_trajectory(obs, act, RESIZE_LENGTH)
    whole = model.estimator.predict_proba(model.features(torch.from_numpy(whole_obs)[None], torch.from_numpy(whole_act)[None]))[0]
    info |= {f"demo/alg2/proba_{s}": float(p) for s, p in zip(model.styles, whole)}
    target = mean.numpy().astype(np.float64)
    return target / np.linalg.norm(target), info


def check_target(cfg) -> None:
    """A written target resolves against the env's styles; an unseen random vector's index is in range (a demo's
    file is checked with the style reward's window: `styleshot.reward.build.check_style_reward`)."""
    if cfg.style.kind in ("mix", "named", "vector"):
        resolve_target(cfg.style, cfg.env.styles)
    if cfg.style.kind == "random" and not (cfg.style.index is not None and 0 <= cfg.style.index < cfg.style.count):
        raise StyleshotError(f"style.index must lie in [0, {cfg.style.count}), got {cfg.style.index}.")
