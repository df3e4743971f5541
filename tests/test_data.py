"""styleshot.data: file round trip, atomic writes, trajectory-level splits, windows, resize, errors."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
import torch

import styleshot
from styleshot import StyleshotError
from styleshot import data
from styleshot.data import (Dataset, Trajectory, make_windows, read_dataset, resize_trajectory,
                            split_indices, write_dataset)

STYLES = ["smooth", "energy", "posture", "speed"]
OBS_DIM, ACT_DIM = 11, 3


def make_traj(rng: np.random.Generator, steps: int, style: str) -> Trajectory:
    terminated = np.zeros(steps, bool)
    terminated[-1] = rng.random() < 0.5
    return Trajectory(observations=rng.normal(size=(steps, OBS_DIM)).astype(np.float32),
                      actions=rng.uniform(-1, 1, size=(steps, ACT_DIM)).astype(np.float32),
                      rewards=rng.normal(size=steps).astype(np.float32),
                      terminated=terminated, truncated=~terminated & (np.arange(steps) == steps - 1),
                      style=style)


def make_trajs(per_style: int = 3, seed: int = 0, lengths=(5, 120)) -> list[Trajectory]:
    rng = np.random.default_rng(seed)
    return [make_traj(rng, int(rng.integers(*lengths)), s) for _ in range(per_style) for s in STYLES]


@pytest.fixture
def written(tmp_path):
    trajs = make_trajs()
    path = write_dataset(tmp_path / "hopper.h5", trajs, env="hopper", styles=STYLES, config_key="abc123")
    return path, trajs


def one_line_naming(exc: pytest.ExceptionInfo, path) -> str:
    msg = str(exc.value)
    assert str(path) in msg and "\n" not in msg and msg.endswith("."), msg
    return msg


# ----------------------------------------------------------------------------- round trip / atomic

def test_round_trip(written):
    path, trajs = written
    ds = read_dataset(path, env="hopper", styles=STYLES)
    assert (ds.env, ds.styles, ds.config_key, ds.styleshot_version) == ("hopper", STYLES, "abc123",
                                                                        styleshot.__version__)
    assert len(ds.trajectories) == len(trajs)
    for a, b in zip(ds.trajectories, trajs):
        assert a.style == b.style
        for name in data.DATASETS:
            x, y = getattr(a, name), getattr(b, name)
            assert x.dtype == y.dtype and np.array_equal(x, y), name
    assert ds.labels.dtype == np.int64
    assert ds.labels.tolist() == [STYLES.index(t.style) for t in trajs]
    with h5py.File(path, "r") as f:
        assert f.attrs["format"] == "styleshot-trajectories" and f.attrs["format_version"] == 1
        assert list(f.attrs["styles"]) == STYLES
        assert sorted(f["trajectories"]) == [f"{i:06d}" for i in range(len(trajs))]
        g = f["trajectories/000005"]
        assert g.attrs["style"] == trajs[5].style and g.attrs["style_index"] == STYLES.index(trajs[5].style)
        assert g["observations"].compression == "gzip"


def test_write_leaves_no_temp_files(written):
    path, _ = written
    assert [p.name for p in path.parent.iterdir()] == [path.name]


def test_invalid_trajectory_writes_nothing(tmp_path):
    trajs = make_trajs()
    trajs[7].actions[3, 1] = np.nan
    with pytest.raises(StyleshotError, match="trajectory 7 contains NaN or inf in its actions"):
        write_dataset(tmp_path / "d.h5", trajs, env="hopper", styles=STYLES, config_key="k")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("breakage, match", [
    (lambda t: setattr(t[2], "rewards", t[2].rewards[:-1]), "trajectory 2 has rewards of shape"),
    (lambda t: setattr(t[4], "observations", t[4].observations[:, :5]), "trajectory 4 has 5 observation"),
    (lambda t: setattr(t[1], "style", "silly"), "trajectory 1 has style 'silly'"),
])
def test_write_validation_messages(tmp_path, breakage, match):
    trajs = make_trajs()
    breakage(trajs)
    with pytest.raises(StyleshotError, match=match) as exc:
        write_dataset(tmp_path / "d.h5", trajs, env="hopper", styles=STYLES, config_key="k")
    one_line_naming(exc, tmp_path / "d.h5")
    assert list(tmp_path.iterdir()) == []


def test_crash_mid_write_keeps_old_file_and_no_temp(written, monkeypatch):
    path, trajs = written
    before = path.read_bytes()
    real = data._write_trajectory

    def crash(group, traj, style_index):
        if group.name.endswith("000003"):
            raise RuntimeError("disk on fire")
        real(group, traj, style_index)

    monkeypatch.setattr(data, "_write_trajectory", crash)
    with pytest.raises(RuntimeError):
        write_dataset(path, make_trajs(seed=1), env="hopper", styles=STYLES, config_key="new")
    with pytest.raises(RuntimeError):
        write_dataset(path.parent / "fresh.h5", trajs, env="hopper", styles=STYLES, config_key="k")
    assert [p.name for p in path.parent.iterdir()] == [path.name]
    assert path.read_bytes() == before


# ----------------------------------------------------------------------------- splits

def test_split_stratified_disjoint_deterministic():
    labels = np.random.default_rng(3).permutation(np.repeat(np.arange(4), 200))
    splits = split_indices(labels, seed=0)
    train, val, test = splits["train"], splits["val"], splits["test"]
    everything = np.concatenate([train, val, test])
    assert len(everything) == len(set(everything.tolist())) == len(labels)
    assert set(everything.tolist()) == set(range(len(labels)))
    assert 4.5 < len(train) / len(val) < 5.1 and 4.5 < len(train) / len(test) < 5.1
    assert abs(len(val) - len(test)) <= 4
    for part in splits.values():
        counts = np.bincount(labels[part], minlength=4)
        assert (counts > 0).all() and counts.max() - counts.min() <= 1
    again = split_indices(labels, seed=0)
    assert all(np.array_equal(splits[k], again[k]) for k in splits)
    other = split_indices(labels, seed=1)
    assert not np.array_equal(splits["train"], other["train"])


def test_split_few_trajectories_every_style_everywhere():
    labels = np.repeat(np.arange(4), 3)
    for part in split_indices(labels, seed=5).values():
        assert sorted(labels[part].tolist()) == [0, 1, 2, 3]
    assert data._counts(200, np.array([4.8, 1, 1])).tolist() == [141, 30, 29]


def test_windows_from_train_split_carry_only_train_ids():
    ds = Dataset("hopper", STYLES, "k", make_trajs(per_style=10, lengths=(20, 150)))
    splits = split_indices(ds.labels, seed=0)
    _, _, labels, ids = make_windows(ds, splits["train"])
    assert set(ids.tolist()) == {i for i in splits["train"].tolist() if len(ds.trajectories[i]) >= 40}
    assert not set(ids.tolist()) & set(splits["val"].tolist() + splits["test"].tolist())
    assert labels.tolist() == ds.labels[ids.numpy()].tolist()


# ----------------------------------------------------------------------------- windows / resize

@pytest.mark.parametrize("stride", [10, 7, 40])
def test_window_counts_and_contents(stride):
    rng = np.random.default_rng(1)
    trajs = [make_traj(rng, t, STYLES[i % 4]) for i, t in enumerate([39, 40, 41, 50, 97, 120, 12])]
    ds = Dataset("hopper", STYLES, "k", trajs)
    obs, act, labels, ids = make_windows(ds, np.arange(len(trajs)), length=40, stride=stride)
    assert obs.dtype == act.dtype == torch.float32 and labels.dtype == ids.dtype == torch.int64
    assert obs.shape[1:] == (40, OBS_DIM) and act.shape[1:] == (40, ACT_DIM)
    counts = np.bincount(ids.numpy(), minlength=len(trajs))
    assert counts.tolist() == [(len(t) - 40) // stride + 1 if len(t) >= 40 else 0 for t in trajs]
    for i in range(len(trajs)):
        rows = np.flatnonzero(ids.numpy() == i)
        for w, row in enumerate(rows):
            start = w * stride
            assert np.array_equal(obs[row].numpy(), trajs[i].observations[start:start + 40])
            assert np.array_equal(act[row].numpy(), trajs[i].actions[start:start + 40])
            assert labels[row] == STYLES.index(trajs[i].style)


def test_only_short_trajectories_give_an_error():
    rng = np.random.default_rng(2)
    ds = Dataset("hopper", STYLES, "k", [make_traj(rng, 30, "smooth"), make_traj(rng, 39, "speed")])
    with pytest.raises(StyleshotError, match="shorter than the window"):
        make_windows(ds, [0, 1])


@pytest.mark.parametrize("steps", [1, 57, 200, 333])
def test_resize_pads_or_truncates_keeping_prefix(steps):
    rng = np.random.default_rng(steps)
    obs, act = rng.normal(size=(steps, OBS_DIM)), rng.normal(size=(steps, ACT_DIM))
    o, a = resize_trajectory(obs, act, length=200)
    assert o.shape == (200, OBS_DIM) and a.shape == (200, ACT_DIM) and o.dtype == np.float32
    keep = min(steps, 200)
    assert np.array_equal(o[:keep], obs[:keep].astype(np.float32))
    assert np.array_equal(a[:keep], act[:keep].astype(np.float32))
    if steps < 200:
        assert (o[keep:] == o[keep - 1]).all() and (a[keep:] == a[keep - 1]).all()


# ----------------------------------------------------------------------------- read errors

def test_missing_file(tmp_path):
    with pytest.raises(StyleshotError, match="does not exist") as exc:
        read_dataset(tmp_path / "nope.h5")
    one_line_naming(exc, tmp_path / "nope.h5")


def test_truncated_file(written):
    path, _ = written
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(StyleshotError, match="truncated or corrupt") as exc:
        read_dataset(path)
    one_line_naming(exc, path)


def test_garbage_file(tmp_path):
    path = tmp_path / "garbage.h5"
    path.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(StyleshotError, match="truncated or corrupt") as exc:
        read_dataset(path)
    one_line_naming(exc, path)


def test_hdf5_of_another_format(tmp_path, written):
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f.create_dataset("x", data=np.zeros(3))
    with pytest.raises(StyleshotError, match="not a styleshot trajectory file") as exc:
        read_dataset(other)
    one_line_naming(exc, other)
    path, _ = written
    with h5py.File(path, "r+") as f:
        del f["trajectories/000002/actions"]
    with pytest.raises(StyleshotError, match=r"trajectory 2 lacks \['actions'\]") as exc:
        read_dataset(path)
    one_line_naming(exc, path)


def test_a_style_index_that_is_not_a_whole_number(written):
    path, _ = written
    with h5py.File(path, "r+") as f:
        f["trajectories/000003"].attrs["style_index"] = "two"
    with pytest.raises(StyleshotError, match="trajectory 3 has a style_index 'two' that is not a whole number") as exc:
        read_dataset(path)
    one_line_naming(exc, path)


def test_other_env(written):
    path, _ = written
    with pytest.raises(StyleshotError, match="holds hopper trajectories, not overcooked") as exc:
        read_dataset(path, env="overcooked")
    one_line_naming(exc, path)


def test_other_styles(written):
    path, _ = written
    for expected in (["smooth", "energy", "posture"], ["energy", "smooth", "posture", "speed"]):
        with pytest.raises(StyleshotError, match="holds the styles") as exc:
            read_dataset(path, styles=expected)
        one_line_naming(exc, path)


@pytest.mark.parametrize("name", ["observations", "rewards"])
def test_nan_or_inf_inside(written, name):
    path, _ = written
    with h5py.File(path, "r+") as f:
        values = f[f"trajectories/000004/{name}"]
        bad = values[()]
        bad.flat[1] = np.inf if name == "rewards" else np.nan
        values[...] = bad
    with pytest.raises(StyleshotError, match=f"trajectory 4 contains NaN or inf in its {name}") as exc:
        read_dataset(path)
    one_line_naming(exc, path)


def test_empty_file(written):
    path, _ = written
    with h5py.File(path, "r+") as f:
        del f["trajectories"]
        f.create_group("trajectories")
    with pytest.raises(StyleshotError, match="holds no trajectories") as exc:
        read_dataset(path)
    one_line_naming(exc, path)
    with pytest.raises(StyleshotError, match="no trajectories to write"):
        write_dataset(path, [], env="hopper", styles=STYLES, config_key="k")
