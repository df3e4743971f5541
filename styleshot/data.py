"""Expert trajectories on disk, trajectory-level splits and discriminator windows.

Rollouts of the expert policies of every style live in ONE HDF5 file. Layout
(format version 1)::

    /                                   root group
      attrs:
        format             str        "styleshot-trajectories"
        format_version     int        1
        env                str        environment name, e.g. "hopper"
        styles             str array  style names in order (variable-length UTF-8);
                                      the order defines the style-vector dimensions
        config_key         str        content key of the config that generated the file
        styleshot_version  str        ``styleshot.__version__`` of the writer
    /trajectories/                      group
      000000/, 000001/, ...             one group per trajectory, six-digit zero-padded
                                        index, contiguous from 000000
        attrs:
          style            str        the label, as a style name (one of root ``styles``)
          style_index      int        its position in root ``styles``
        datasets (T >= 1 steps; obs_dim and act_dim are the same in every trajectory):
          observations     float32 [T, obs_dim]
          actions          float32 [T, act_dim]
          rewards          float32 [T]
          terminated       bool    [T]
          truncated        bool    [T]

Every dataset is stored chunked with the lossless ``gzip`` filter at level 4 plus the
(lossless) byte-shuffle filter, so a file reads back bit-for-bit. Observations,
actions and rewards are finite (no NaN or inf): the writer refuses them and the
reader rejects them.

Two views of a trajectory feed the style discriminator, and they must not be mixed:

* ``make_windows``: windows of L = 40 consecutive steps (the training samples);
* ``resize_trajectory``: the whole trajectory cut or padded to 200 steps (Alg. 2).

Splits are made BY TRAJECTORY (``split_indices``), before windowing, so no window of
a trajectory leaks from train into val or test.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import h5py
import numpy as np
import torch

from styleshot import StyleshotError, __version__
from styleshot.atomic import atomic_path

FORMAT = "styleshot-trajectories"
FORMAT_VERSION = 1
DATASETS = ("observations", "actions", "rewards", "terminated", "truncated")
SPLITS = ("train", "val", "test")
WINDOW_LENGTH = 40
WINDOW_STRIDE = 10
RESIZE_LENGTH = 200
_COMPRESSION = {"compression": "gzip", "compression_opts": 4, "shuffle": True}


@dataclass(eq=False)
class Trajectory:
    """One rollout: T steps of numpy arrays plus the name of the style that produced it."""

    observations: np.ndarray  # float32 [T, obs_dim]
    actions: np.ndarray       # float32 [T, act_dim]
    rewards: np.ndarray       # float32 [T]
    terminated: np.ndarray    # bool [T]
    truncated: np.ndarray     # bool [T]
    style: str

    def __len__(self) -> int:
        return int(np.shape(self.observations)[0])


@dataclass(eq=False)
class Dataset:
    """The trajectories of one file; ``labels[i]`` is the style index of ``trajectories[i]``."""

    env: str
    styles: list[str]
    config_key: str
    trajectories: list[Trajectory]
    styleshot_version: str = __version__
    labels: np.ndarray = field(init=False)  # int64 [n_trajectories]

    def __post_init__(self) -> None:
        index = {s: i for i, s in enumerate(self.styles)}
        unknown = sorted({t.style for t in self.trajectories} - set(index))
        if unknown:
            raise StyleshotError(f"trajectory styles {unknown} are not among the dataset styles {self.styles}.")
        self.labels = np.array([index[t.style] for t in self.trajectories], dtype=np.int64)

    @property
    def obs_dim(self) -> int:
        return int(self.trajectories[0].observations.shape[1])

    @property
    def act_dim(self) -> int:
        return int(self.trajectories[0].actions.shape[1])


# ----------------------------------------------------------------------------- validation

def _problem(traj: Trajectory, styles: Sequence[str], obs_dim: int, act_dim: int) -> str | None:
    """What is wrong with `traj` (a phrase that follows "trajectory N"), or None."""
    obs, act = np.asarray(traj.observations), np.asarray(traj.actions)
    if obs.ndim != 2 or act.ndim != 2:
        return f"needs 2-D observations and actions, got shapes {obs.shape} and {act.shape}"
    steps = obs.shape[0]
    if steps == 0:
        return "has no steps"
    for name in DATASETS[1:]:
        n = np.shape(getattr(traj, name))[:1]
        if np.ndim(getattr(traj, name)) != (2 if name == "actions" else 1) or n != (steps,):
            return f"has {name} of shape {np.shape(getattr(traj, name))} for {steps} observations"
    if obs.shape[1] != obs_dim:
        return f"has {obs.shape[1]} observation dimensions where the first trajectory has {obs_dim}"
    if act.shape[1] != act_dim:
        return f"has {act.shape[1]} action dimensions where the first trajectory has {act_dim}"
    for name in DATASETS[:3]:
        if not np.isfinite(np.asarray(getattr(traj, name), dtype=np.float32)).all():
            return f"contains NaN or inf in its {name}"
    if traj.style not in styles:
        return f"has style {traj.style!r}, which is not one of {list(styles)}"
    return None


def _check_styles(styles: Sequence[str]) -> list[str]:
    styles = [str(s) for s in styles]
    if not styles or len(set(styles)) != len(styles):
        raise StyleshotError(f"styles must be a non-empty list of distinct names, got {styles}.")
    return styles


# ----------------------------------------------------------------------------- write

def _write_trajectory(group: h5py.Group, traj: Trajectory, style_index: int) -> None:
    group.attrs["style"] = traj.style
    group.attrs["style_index"] = style_index
    for name, dtype in zip(DATASETS, (np.float32, np.float32, np.float32, bool, bool)):
        group.create_dataset(name, data=np.asarray(getattr(traj, name), dtype=dtype), **_COMPRESSION)


def write_dataset(path: str | os.PathLike, trajectories: Sequence[Trajectory], env: str,
                  styles: Sequence[str], config_key: str) -> Path:
    """Validate `trajectories`, then write them atomically to `path` (schema: module docstring).

    The file is written to a temporary file in the same folder and moved onto `path`
    with ``os.replace``: a failure at any point leaves no partial file at `path` (an
    existing file there stays as it was) and no temporary file behind.
    """
    path = Path(path)
    styles = _check_styles(styles)
    if not trajectories:
        raise StyleshotError(f"no trajectories to write to {path}.")
    obs_dim = np.shape(trajectories[0].observations)[-1] if np.ndim(trajectories[0].observations) == 2 else -1
    act_dim = np.shape(trajectories[0].actions)[-1] if np.ndim(trajectories[0].actions) == 2 else -1
    for i, traj in enumerate(trajectories):
        problem = _problem(traj, styles, obs_dim, act_dim)
        if problem:
            raise StyleshotError(f"cannot write {path}: trajectory {i} {problem}.")

    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        f.attrs["format"] = FORMAT
        f.attrs["format_version"] = FORMAT_VERSION
        f.attrs["env"] = str(env)
        f.attrs["styles"] = np.array(styles, dtype=h5py.string_dtype())
        f.attrs["config_key"] = str(config_key)
        f.attrs["styleshot_version"] = __version__
        root = f.create_group("trajectories")
        for i, traj in enumerate(trajectories):
            _write_trajectory(root.create_group(f"{i:06d}"), traj, styles.index(traj.style))
    return path


# ----------------------------------------------------------------------------- read

def _str_list(value) -> list[str]:
    if isinstance(value, bytes):
        value = value.decode()
    if isinstance(value, str):  # also accept a JSON-encoded list
        value = json.loads(value)
    return [v.decode() if isinstance(v, bytes) else str(v) for v in np.atleast_1d(value)]


def read_dataset(path: str | os.PathLike, env: str | None = None,
                 styles: Sequence[str] | None = None) -> Dataset:
    """Read and validate a trajectory file; `env` / `styles`, when given, must match it.

    Every problem (missing, truncated or corrupt file, another format, another env,
    other style names or order, NaN or inf, no trajectories) raises a one-sentence
    ``StyleshotError`` naming the file.
    """
    path = Path(path)
    if not path.exists():
        raise StyleshotError(f"trajectory file {path} does not exist.")
    if not path.is_file():
        raise StyleshotError(f"trajectory file {path} is not a file.")
    try:
        with h5py.File(path, "r") as f:
            return _read_open(f, path, env, styles)
    except OSError as exc:
        raise StyleshotError(f"trajectory file {path} is truncated or corrupt "
                             f"(HDF5 cannot read it), so regenerate it.") from exc


def _read_open(f: h5py.File, path: Path, env: str | None, styles: Sequence[str] | None) -> Dataset:
    def fail(problem: str) -> StyleshotError:
        return StyleshotError(f"trajectory file {path} {problem}.")

    fmt = f.attrs.get("format")
    if not (isinstance(fmt, str) and fmt == FORMAT):
        raise fail(f"is not a styleshot trajectory file (its format attribute is {fmt!r}, not {FORMAT!r})")
    version = f.attrs.get("format_version")
    if not (np.ndim(version) == 0 and version == FORMAT_VERSION):
        raise fail(f"has format version {version}, but this styleshot reads version {FORMAT_VERSION}")
    missing = [k for k in ("env", "styles", "config_key") if k not in f.attrs]
    if missing or not isinstance(f.get("trajectories"), h5py.Group):
        raise fail(f"is not a styleshot trajectory file (it lacks {missing or ['trajectories']})")
    file_env = str(f.attrs["env"])
    try:
        file_styles = _str_list(f.attrs["styles"])
    except (ValueError, TypeError):
        raise fail("is not a styleshot trajectory file (its styles attribute is not a list of names)")
    if env is not None and file_env != env:
        raise fail(f"holds {file_env} trajectories, not {env}")
    if styles is not None and file_styles != [str(s) for s in styles]:
        raise fail(f"holds the styles {file_styles}, not the expected {list(styles)}")

    root = f["trajectories"]
    names = list(root.keys())
    if not names:
        raise fail("holds no trajectories")
    if sorted(names) != [f"{i:06d}" for i in range(len(names))]:
        raise fail("is not a styleshot trajectory file (its trajectory groups are not numbered "
                   "000000, 000001, ...)")
    trajectories: list[Trajectory] = []
    obs_dim = act_dim = None
    for i in range(len(names)):
        group = root[f"{i:06d}"]
        lacking = [k for k in DATASETS if not isinstance(group.get(k), h5py.Dataset)]
        lacking += [k for k in ("style", "style_index") if k not in group.attrs]
        if lacking:
            raise fail(f"is not a styleshot trajectory file (trajectory {i} lacks {lacking})")
        arrays = {k: group[k][()] for k in DATASETS}
        traj = Trajectory(**arrays, style=str(group.attrs["style"]))
        if obs_dim is None:
            obs_dim = traj.observations.shape[-1] if traj.observations.ndim == 2 else -1
            act_dim = traj.actions.shape[-1] if traj.actions.ndim == 2 else -1
        problem = _problem(traj, file_styles, obs_dim, act_dim)
        index = group.attrs["style_index"]
        if problem is None and not (np.ndim(index) == 0 and np.issubdtype(np.asarray(index).dtype, np.integer)):
            problem = f"has a style_index {index!r} that is not a whole number"
        elif problem is None and file_styles.index(traj.style) != int(index):
            problem = f"has style_index {int(index)} that disagrees with its style {traj.style!r}"
        if problem:
            raise fail(f"is invalid: trajectory {i} {problem}")
        trajectories.append(traj)
    return Dataset(env=file_env, styles=file_styles, config_key=str(f.attrs["config_key"]),
                   trajectories=trajectories,
                   styleshot_version=str(f.attrs.get("styleshot_version", "unknown")))


# ----------------------------------------------------------------------------- splits

def split_indices(labels: Sequence[int] | np.ndarray, ratios: Sequence[float] = (4.8, 1.0, 1.0),
                  *, seed: int) -> dict[str, np.ndarray]:
    """Trajectory indices for "train", "val" and "test", stratified per style.

    For each style with n trajectories, split k gets ``n * ratios[k] / sum(ratios)``
    trajectories, rounded by the largest-remainder method (floor everything, then give
    the leftover trajectories one each to the largest fractional parts, ties to the
    earlier split), so the counts always sum to n. Then, if n is at least the number of
    splits with a positive ratio (3 by default), each such split that got none takes one
    from the currently largest split. Example: 200 per style gives 141 / 30 / 29, and
    3 per style gives 1 / 1 / 1. Which trajectories go where is a seeded permutation
    (``numpy.random.default_rng(seed)``), so the result is deterministic for a seed.
    The splits are disjoint, cover every index, and are returned sorted (int64).
    """
    labels = np.asarray(labels)
    if labels.ndim != 1 or not np.issubdtype(labels.dtype, np.integer):
        raise StyleshotError(f"labels must be a 1-D array of style indices, got {labels.dtype} {labels.shape}.")
    ratios = np.asarray(ratios, dtype=float)
    if ratios.shape != (len(SPLITS),) or not np.isfinite(ratios).all() or (ratios < 0).any() or ratios.sum() <= 0:
        raise StyleshotError(f"ratios must be {len(SPLITS)} non-negative numbers with a positive sum, got {ratios.tolist()}.")
    rng = np.random.default_rng(seed)
    parts: list[list[np.ndarray]] = [[] for _ in SPLITS]
    for style in np.unique(labels):
        members = rng.permutation(np.flatnonzero(labels == style))
        counts = _counts(len(members), ratios)
        for k, chunk in enumerate(np.split(members, np.cumsum(counts)[:-1])):
            parts[k].append(chunk)
    return {name: np.sort(np.concatenate(p)).astype(np.int64) if p else np.zeros(0, np.int64)
            for name, p in zip(SPLITS, parts)}


def _counts(n: int, ratios: np.ndarray) -> np.ndarray:
    exact = n * ratios / ratios.sum()
    counts = np.floor(exact).astype(int)
    order = np.argsort(-(exact - counts), kind="stable")
    counts[order[: n - counts.sum()]] += 1
    positive = ratios > 0
    if n >= positive.sum():
        for k in np.flatnonzero(positive & (counts == 0)):
            counts[np.argmax(counts)] -= 1
            counts[k] += 1
    return counts


# ----------------------------------------------------------------------------- two views

def make_windows(dataset: Dataset, indices: Sequence[int] | np.ndarray, length: int = WINDOW_LENGTH,
                 stride: int = WINDOW_STRIDE) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Windows of `length` consecutive steps from the trajectories `indices` only.

    A trajectory of T steps gives the windows starting at 0, stride, 2*stride, ... —
    ``(T - length) // stride + 1`` of them, none when T < length. The default stride of
    10 (overlapping windows) is for training data; pass ``stride=length`` for
    non-overlapping evaluation windows. Returns ``(obs [N, L, obs_dim], act [N, L,
    act_dim], labels [N], traj_ids [N])``: float32 tensors, then int64 style indices
    and int64 trajectory indices into ``dataset.trajectories``.
    """
    if length < 1 or stride < 1:
        raise StyleshotError(f"window length and stride must be positive, got {length} and {stride}.")
    indices = np.asarray(indices, dtype=np.int64).reshape(-1)
    n = len(dataset.trajectories)
    if ((indices < 0) | (indices >= n)).any():
        raise StyleshotError(f"trajectory indices must lie in [0, {n}), got {indices.min()}..{indices.max()}.")
    obs, act, labels, ids = [], [], [], []
    offsets = np.arange(length)
    for i in indices:
        traj = dataset.trajectories[i]
        starts = np.arange(0, len(traj) - length + 1, stride)
        if len(starts) == 0:
            continue
        steps = starts[:, None] + offsets
        obs.append(np.asarray(traj.observations, dtype=np.float32)[steps])
        act.append(np.asarray(traj.actions, dtype=np.float32)[steps])
        labels.append(np.full(len(starts), dataset.labels[i], dtype=np.int64))
        ids.append(np.full(len(starts), i, dtype=np.int64))
    if not obs:
        raise StyleshotError(f"no {length}-step window fits: the {len(indices)} selected trajectories "
                             f"are all shorter than the window.")
    return tuple(torch.from_numpy(np.concatenate(x)) for x in (obs, act, labels, ids))


def resize_trajectory(obs: np.ndarray, act: np.ndarray, length: int = RESIZE_LENGTH) -> tuple[np.ndarray, np.ndarray]:
    """The whole trajectory as exactly `length` steps (the paper's Alg. 2 view).

    Longer trajectories are truncated to their first `length` steps; shorter ones are
    padded by repeating their last step (observation and action) until `length`, so the
    original steps are always the prefix. Returns float32 ``obs [length, obs_dim]`` and
    ``act [length, act_dim]``.

    This is a DIFFERENT view from the 40-step windows of ``make_windows``: style vectors
    computed from resized whole trajectories must never be mixed (compared, pooled or
    trained together) with style vectors computed from windows.
    """
    obs, act = np.asarray(obs, dtype=np.float32), np.asarray(act, dtype=np.float32)
    if obs.ndim != 2 or act.ndim != 2 or len(obs) != len(act) or len(obs) == 0:
        raise StyleshotError(f"resize needs non-empty 2-D observations and actions of equal length, "
                             f"got shapes {obs.shape} and {act.shape}.")
    if length < 1:
        raise StyleshotError(f"resize length must be positive, got {length}.")
    steps = np.minimum(np.arange(length), len(obs) - 1)
    return obs[steps], act[steps]
