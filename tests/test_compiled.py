"""Compiled discriminators equal their sklearn estimators; the two discriminator benchmarks report ratios."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from sklearn.datasets import make_blobs
from sklearn.ensemble import RandomForestClassifier

from styleshot import bench
from styleshot.discriminator import (
    GranularBallDiscriminator,
    KMeansRFDiscriminator,
    RandomForestDiscriminator,
)
from styleshot.discriminator import compiled as compiled_module
from styleshot.discriminator.compiled import compile_discriminator

N_FEATURES = 8


@pytest.fixture(scope="module")
def data():
    """Overlapping 4-class blobs (float32, as features are), with string labels, and random inputs."""
    X, y = make_blobs(n_samples=400, centers=4, n_features=N_FEATURES, cluster_std=2.5, random_state=0)
    rng = np.random.default_rng(1)
    X_random = rng.normal(scale=2 * X.std(), size=(64, N_FEATURES)) + X.mean(0)
    return X.astype(np.float32), np.array(list("abcd"))[y], X_random.astype(np.float32)


ESTIMATORS = {
    "gb_default": lambda: GranularBallDiscriminator(n_estimators=20, random_state=0),
    "gb_ball_inverse": lambda: GranularBallDiscriminator(n_estimators=20, rule="ball",
                                                         style_vector="inverse_distance", random_state=0),
    "gb_forest_vector": lambda: GranularBallDiscriminator(n_estimators=20, style_vector="forest", random_state=0),
    "gb_ball_blend": lambda: GranularBallDiscriminator(n_estimators=20, rule="ball", random_state=0),
    "gb_softmin": lambda: GranularBallDiscriminator(n_estimators=20, style_vector="softmin", random_state=0),
    "kmeans_rf": lambda: KMeansRFDiscriminator(n_estimators=20, random_state=0),
    "random_forest": lambda: RandomForestDiscriminator(n_estimators=20, random_state=0),
    # impure leaves (probabilities that are not k/T) and two-tree ties (0.5/0.5) test the summing order
    "random_forest_shallow": lambda: RandomForestDiscriminator(n_estimators=7, max_depth=3, random_state=0),
    "random_forest_two_trees": lambda: RandomForestDiscriminator(n_estimators=2, random_state=0),
}


@pytest.fixture(scope="module")
def fitted(data):
    X, y, _ = data
    return {name: make().fit(X, y) for name, make in ESTIMATORS.items()}


def assert_parity(est, X):
    cd = compile_discriminator(est)
    Xt = torch.from_numpy(X)
    proba, style, pred = cd.predict_proba(Xt), cd.transform(Xt), cd.predict(Xt)
    assert proba.dtype == style.dtype == torch.float32 and pred.dtype == torch.long
    assert proba.shape == style.shape == (len(X), len(est.classes_)) and pred.shape == (len(X),)
    np.testing.assert_allclose(proba.numpy(), est.predict_proba(X), rtol=0, atol=1e-6)
    np.testing.assert_allclose(style.numpy(), est.transform(X), rtol=0, atol=1e-6)
    np.testing.assert_array_equal(est.classes_[pred.numpy()], est.predict(X))


@pytest.mark.parametrize("name", ESTIMATORS)
@pytest.mark.parametrize("inputs", ["train", "random"])
@pytest.mark.parametrize("batch", [1, 64])
def test_compiled_matches_sklearn(fitted, data, name, inputs, batch):
    X_train, _, X_random = data
    X = (X_train if inputs == "train" else X_random)[:batch]
    assert_parity(fitted[name], X)


@pytest.mark.parametrize("limit", [0, 1 << 40])
@pytest.mark.parametrize("name", ["gb_default", "random_forest_shallow", "random_forest"])
def test_both_traversals_match_sklearn(fitted, data, monkeypatch, name, limit):
    """The per-level gather (limit 0) and the all-nodes-at-once walk (huge limit) give sklearn's answer."""
    monkeypatch.setattr(compiled_module, "DENSE_LIMIT", limit)
    X_train, _, X_random = data
    for X in (X_train[:1], X_train, X_random[:1], X_random):
        assert_parity(fitted[name], X)


@pytest.mark.parametrize("limit", [0, 1 << 40])
def test_inputs_on_thresholds_go_left_as_in_sklearn(fitted, monkeypatch, limit):
    """x equal to a split threshold (rounded to float32), and one float32 step either side of it."""
    monkeypatch.setattr(compiled_module, "DENSE_LIMIT", limit)
    est = fitted["random_forest"]
    tree = est.forest_.estimators_[0].tree_
    inner = np.flatnonzero(tree.children_left >= 0)
    rows = []
    for node in inner[:40]:
        t = np.float32(tree.threshold[node])
        for value in (np.nextafter(t, np.float32(-np.inf)), t, np.nextafter(t, np.float32(np.inf))):
            row = np.zeros(N_FEATURES, dtype=np.float32)
            row[tree.feature[node]] = value
            rows.append(row)
    assert_parity(est, np.array(rows))


def test_the_forest_is_flattened_with_every_tree_and_its_depth(fitted):
    est = fitted["random_forest"]
    forest = compile_discriminator(est).forest
    trees = [e.tree_ for e in est.forest_.estimators_]
    assert forest.n_nodes == sum(t.node_count for t in trees) and forest.n_trees == len(trees)
    assert forest.depth == max(t.max_depth for t in trees)
    leaf = forest.left_child == torch.arange(forest.n_nodes)
    assert int(leaf.sum()) == sum(int((t.children_left < 0).sum()) for t in trees)
    assert torch.isinf(forest.threshold[leaf]).all()


def test_transform_rows_lie_on_the_simplex(fitted, data):
    style = compile_discriminator(fitted["gb_default"]).transform(torch.from_numpy(data[2]))
    assert (style >= 0).all() and torch.allclose(style.sum(1), torch.ones(len(style)), atol=1e-6)


def test_wrong_feature_width_raises(fitted, data):
    cd = compile_discriminator(fitted["gb_default"])
    X = torch.from_numpy(data[0][:3, :-1])
    for method in (cd.predict_proba, cd.transform, cd.predict):
        with pytest.raises(ValueError, match=rf"{N_FEATURES} features.*got {N_FEATURES - 1}\."):
            method(X)
    with pytest.raises(ValueError, match=rf"{N_FEATURES} features"):
        cd.transform(torch.zeros(N_FEATURES))


@pytest.mark.parametrize("cls", [GranularBallDiscriminator, KMeansRFDiscriminator, RandomForestDiscriminator])
def test_unfitted_estimator_raises(cls):
    with pytest.raises(ValueError, match=f"This {cls.__name__} is not fitted"):
        compile_discriminator(cls())


def test_unsupported_estimator_raises(data):
    X, y, _ = data
    with pytest.raises(ValueError, match="got RandomForestClassifier"):
        compile_discriminator(RandomForestClassifier(n_estimators=2).fit(X, y))


def test_compiled_runs_without_autograd(fitted, data):
    X = torch.from_numpy(data[0][:4]).requires_grad_()
    style = compile_discriminator(fitted["gb_default"]).transform(X)
    assert not style.requires_grad
    style *= 2  # an ordinary tensor: usable in place in the reward path


def test_style_windows_are_standardised_and_labelled():
    X, y = bench.style_windows(500, 50, classes=4, separation=6.0)
    assert X.shape == (500, 50) and X.dtype == np.float32 and set(np.unique(y)) == {0, 1, 2, 3}
    np.testing.assert_allclose(X.mean(0), 0, atol=1e-5)
    np.testing.assert_allclose(X.std(0), 1, atol=1e-4)


def test_discriminator_infer_bench_reports_the_ratio():
    cfg = bench.compose(["profile=smoke"])
    out = bench.bench_discriminator_infer(cfg, trials=3, windows=200, calls=5)
    assert out["name"] == "discriminator_infer" and out["value"] > 0 and out["baseline"] > 0
    assert out["ratio"] == pytest.approx(out["value"] / out["baseline"], rel=1e-2)
    assert out["unit"] == "windows/s" and out["batch"] == 1 and out["windows"] == 200
    assert out["features"] == 50 and out["classes"] == 4 and out["discriminator"] == "granular_ball"
    assert out["balls"] > 0 and out["forest_nodes"] > 0


def test_discriminator_fit_bench_reports_our_time_over_the_forests():
    cfg = bench.compose(["profile=smoke"])
    out = bench.bench_discriminator_fit(cfg, trials=3, windows=150)
    assert out["name"] == "discriminator_fit" and out["unit"] == "ms/fit"
    assert out["value"] > 0 and out["baseline"] > 0 and out["windows"] == 150 and out["features"] == 50
    assert out["ratio"] == pytest.approx(out["value"] / out["baseline"], rel=1e-2)


def test_benches_are_registered_for_the_cli():
    assert {"discriminator_infer", "discriminator_fit"} <= set(bench.BENCHES)


def test_a_class_without_balls_compiles_but_has_no_inverse_distance_style(fitted, data):
    est = copy.deepcopy(fitted["gb_default"])
    est.ball_labels_ = np.where(est.ball_labels_ == 3, 0, est.ball_labels_)
    cd = compile_discriminator(est)
    X = torch.from_numpy(data[0][:2])
    assert cd.predict_proba(X).shape == (2, 4)
    with pytest.raises(ValueError, match="has no ball"):
        cd.transform(X)
