"""Segment features: shapes, batch invariance, meaningful directions, the Standardizer, errors."""

from __future__ import annotations

import math

import pytest
import torch

from styleshot.features import (
    HOPPER_FEATURE_NAMES,
    N_BANDS,
    Standardizer,
    hopper_features,
    sliding_windows,
)

L = 40
F = len(HOPPER_FEATURE_NAMES)


def col(name: str) -> int:
    return HOPPER_FEATURE_NAMES.index(name)


def bands(signal: str) -> list[int]:
    return [col(f"fft_{signal}_band{k}") for k in range(N_BANDS)]


def windows(b: int, length: int = L, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(b, length, 11, generator=g)
    obs[..., 0] += 1.25  # torso height
    act = torch.rand(b, length, 3, generator=g) * 2 - 1
    return obs, act


def with_actions(act: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """A single window [1, L, ...] with quiet observations and the given actions [L, 3]."""
    obs = torch.zeros(1, act.shape[0], 11)
    obs[..., 0] = 1.25
    return obs, act.unsqueeze(0)


def test_names_are_unique_and_match_the_width():
    assert len(HOPPER_FEATURE_NAMES) == len(set(HOPPER_FEATURE_NAMES))
    assert hopper_features(*windows(2)).shape[-1] == len(HOPPER_FEATURE_NAMES)


@pytest.mark.parametrize("b", [1, 3, 64])
def test_shape_dtype_finite(b):
    out = hopper_features(*windows(b))
    assert out.shape == (b, F)
    assert out.dtype == torch.float32
    assert torch.isfinite(out).all()


def test_float64_inputs_give_float32():
    obs, act = windows(2)
    assert hopper_features(obs.double(), act.double()).dtype == torch.float32


def test_shortest_window_works():
    out = hopper_features(*windows(4, length=3))
    assert out.shape == (4, F) and torch.isfinite(out).all()


def test_batch_invariance():
    obs, act = windows(16)
    full = hopper_features(obs, act)
    one_by_one = torch.cat([hopper_features(obs[i:i + 1], act[i:i + 1]) for i in range(16)])
    torch.testing.assert_close(full, one_by_one, rtol=1e-6, atol=1e-6)
    perm = torch.randperm(16, generator=torch.Generator().manual_seed(1))
    torch.testing.assert_close(hopper_features(obs[perm], act[perm]), full[perm], rtol=1e-6, atol=1e-6)


def test_sliding_windows_count_and_content():
    x = torch.arange(100 * 2, dtype=torch.float32).reshape(100, 2)
    for length, stride in [(40, 1), (40, 7), (100, 3), (1, 1)]:
        w = sliding_windows(x, length, stride)
        n = (100 - length) // stride + 1
        assert w.shape == (n, length, 2)
        for k in range(n):
            assert torch.equal(w[k], x[k * stride:k * stride + length])


def test_sliding_windows_feed_the_features():
    obs, act = windows(1, length=100)
    w_obs, w_act = sliding_windows(obs[0], L, 10), sliding_windows(act[0], L, 10)
    out = hopper_features(w_obs, w_act)
    assert out.shape == (7, F)
    torch.testing.assert_close(out[2], hopper_features(obs[:, 20:60], act[:, 20:60])[0])


def test_jitter_beats_slow_sine():
    g = torch.Generator().manual_seed(3)
    jitter = torch.randint(0, 2, (L, 3), generator=g).float() * 2 - 1
    t = torch.arange(L, dtype=torch.float32)
    sine = torch.sin(2 * math.pi * t / L).unsqueeze(-1).repeat(1, 3)
    fj, fs = hopper_features(*with_actions(jitter))[0], hopper_features(*with_actions(sine))[0]
    assert fj[col("act_change_mean")] > fs[col("act_change_mean")]
    assert fj[col("act_change_max")] > fs[col("act_change_max")]
    assert fj[col("act_jerk_mean")] > fs[col("act_jerk_mean")]
    for name in ("thigh", "leg", "foot"):
        high = bands(f"act_{name}")[-1]
        assert fj[high] > fs[high] + 0.1
        torch.testing.assert_close(fj[bands(f"act_{name}")].sum(), torch.tensor(1.0))
        assert fs[bands(f"act_{name}")[0]] > 0.99  # one slow period: all power in the lowest band


def test_band_shares_are_scale_free():
    g = torch.Generator().manual_seed(4)
    act = torch.rand(L, 3, generator=g) * 2 - 1
    a, b = hopper_features(*with_actions(act))[0], hopper_features(*with_actions(0.01 * act))[0]
    idx = bands("act_thigh") + bands("act_leg") + bands("act_foot")
    torch.testing.assert_close(a[idx], b[idx], rtol=1e-4, atol=1e-5)


def test_faster_window_has_larger_forward_velocity():
    obs, act = windows(1)
    fast = obs.clone()
    fast[..., 5] += 2.0
    slow_f, fast_f = hopper_features(obs, act)[0], hopper_features(fast, act)[0]
    assert fast_f[col("obs_mean_x_vel")] > slow_f[col("obs_mean_x_vel")] + 1.9


def test_posture_and_energy_directions():
    obs, act = windows(1)
    tilted = obs.clone()
    tilted[..., 1] += 0.5
    lower = obs.clone()
    lower[..., 0] -= 0.3
    base = hopper_features(obs, act)[0]
    assert hopper_features(tilted, act)[0][col("torso_angle_abs_mean")] > base[col("torso_angle_abs_mean")]
    assert hopper_features(lower, act)[0][col("z_min")] < base[col("z_min")]
    assert hopper_features(obs, 0.5 * act)[0][col("act_energy_mean")] < base[col("act_energy_mean")]


@pytest.mark.parametrize("value", [0.0, 0.3, -0.77])
def test_constant_actions_give_zero_change_and_zero_bands(value):
    out = hopper_features(*with_actions(torch.full((L, 3), value)))[0]
    assert torch.isfinite(out).all()
    for name in ("act_change_mean", "act_change_max", "act_jerk_mean"):
        assert out[col(name)] == 0.0
    idx = bands("act_thigh") + bands("act_leg") + bands("act_foot") + bands("torso_angle")
    assert torch.equal(out[idx], torch.zeros(len(idx)))


# ---------------------------------------------------------------- Standardizer

def fitted_set() -> torch.Tensor:
    feats = hopper_features(*windows(200, seed=5))
    feats[:, 3] = 0.7  # a constant column
    return feats


def test_standardizer_zero_mean_unit_std():
    feats = fitted_set()
    z = Standardizer().fit(feats).transform(feats)
    assert torch.isfinite(z).all()
    varying = [j for j in range(F) if j != 3 and feats[:, j].std() > 1e-3]
    torch.testing.assert_close(z.mean(0), torch.zeros(F), atol=1e-4, rtol=0)
    torch.testing.assert_close(z[:, varying].std(0, correction=0), torch.ones(len(varying)), atol=1e-4, rtol=0)
    assert torch.equal(z[:, 3], torch.zeros(200))


def test_standardizer_round_trip(tmp_path):
    feats = fitted_set()
    s = Standardizer().fit(feats[:150])
    torch.save(s.state_dict(), tmp_path / "std.pt")
    loaded = Standardizer.from_state_dict(torch.load(tmp_path / "std.pt", weights_only=True))
    assert torch.equal(loaded.transform(feats[150:]), s.transform(feats[150:]))


def test_standardizer_width_mismatch():
    s = Standardizer().fit(fitted_set())
    with pytest.raises(ValueError, match=rf"fitted on {F} features, got shape \[5, {F - 1}\]"):
        s.transform(torch.zeros(5, F - 1))


def test_standardizer_errors():
    with pytest.raises(ValueError, match="not fitted"):
        Standardizer().transform(torch.zeros(2, F))
    with pytest.raises(ValueError, match="not fitted"):
        Standardizer().state_dict()
    with pytest.raises(ValueError, match=r"shape \[N >= 1, F\], got \[0, 4\]"):
        Standardizer().fit(torch.zeros(0, 4))
    with pytest.raises(ValueError, match="NaN or inf"):
        Standardizer().fit(torch.tensor([[1.0, float("nan")]]))
    with pytest.raises(ValueError, match="missing std"):
        Standardizer.from_state_dict({"mean": torch.zeros(3), "eps": 1e-6})


# ---------------------------------------------------------------- input errors

def test_sliding_windows_too_short():
    with pytest.raises(ValueError, match="has 30 steps, shorter than the window of 40"):
        sliding_windows(torch.zeros(30, 11), 40)
    with pytest.raises(ValueError, match="length >= 1 and stride >= 1"):
        sliding_windows(torch.zeros(30, 11), 10, stride=0)


@pytest.mark.parametrize("obs_shape, act_shape, message", [
    ((4, L, 10), (4, L, 3), r"observations must have shape \[batch, window, 11\], got \[4, 40, 10\]"),
    ((L, 11), (4, L, 3), r"observations must have shape \[batch, window, 11\], got \[40, 11\]"),
    ((4, L, 11), (4, L, 2), r"actions must have shape \[batch, window, 3\], got \[4, 40, 2\]"),
    ((4, L, 11), (4, L, 3, 1), r"actions must have shape \[batch, window, 3\], got \[4, 40, 3, 1\]"),
    ((4, L, 11), (5, L, 3), r"share \[batch, window\], got \[4, 40\] and \[5, 40\]"),
    ((4, L, 11), (4, L - 1, 3), r"share \[batch, window\], got \[4, 40\] and \[4, 39\]"),
    ((4, 2, 11), (4, 2, 3), "window must have at least 3 steps, got 2"),
])
def test_bad_shapes(obs_shape, act_shape, message):
    with pytest.raises(ValueError, match=message):
        hopper_features(torch.zeros(obs_shape), torch.zeros(act_shape))


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_inputs(bad):
    obs, act = windows(2)
    obs_bad = obs.clone()
    obs_bad[1, 7, 4] = bad
    with pytest.raises(ValueError, match="observations contain NaN or inf"):
        hopper_features(obs_bad, act)
    act_bad = act.clone()
    act_bad[0, 0, 2] = bad
    with pytest.raises(ValueError, match="actions contain NaN or inf"):
        hopper_features(obs, act_bad)


def test_non_tensor_input():
    with pytest.raises(ValueError, match="observations must be a torch.Tensor, got list"):
        hopper_features([[0.0] * 11] * L, torch.zeros(1, L, 3))
