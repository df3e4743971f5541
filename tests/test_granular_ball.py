"""GranularBallDiscriminator: ball invariants, sklearn compatibility, pickle-free persistence,
style vectors on the simplex, clear errors, and accuracy against an untuned kNN."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest
import skops.io as sio
from sklearn.datasets import load_breast_cancer, load_iris, load_wine, make_blobs
from sklearn.model_selection import StratifiedKFold
from sklearn.neighbors import KNeighborsClassifier
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.utils.estimator_checks import check_estimator

from styleshot.discriminator import GranularBallDiscriminator
from styleshot.discriminator.granular_ball import BALL_RULE_EXPECTED_FAILED_CHECKS
from styleshot.discriminator.persistence import FOREST_TYPES


CENTERS = np.array([[-6.0, -6.0], [6.0, -6.0], [-6.0, 6.0], [6.0, 6.0]])


def blobs(std=1.0, n=400, seed=0):
    """4 classes of known clusters around CENTERS (uneven sizes, so balancing has work to do)."""
    return make_blobs(n_samples=[n // 4 + 30, n // 4, n // 4, n // 4 - 20], centers=CENTERS,
                      cluster_std=std, random_state=seed)


@pytest.fixture(scope="module")
def fitted():
    X, y = blobs()
    return GranularBallDiscriminator(random_state=0).fit(X, y), X, y


def assert_ball_invariants(gb, y):
    balls = gb.balls_
    assert all(b.purity >= gb.purity or b.size <= gb.min_samples for b in balls)
    assert all(np.isfinite(b.radius) and b.radius > 0 and np.isfinite(b.radius_norm) for b in balls)
    assert np.isclose(np.median([b.radius_norm for b in balls]), 1.0)
    assert sum(b.size for b in balls) == gb.n_balanced_samples_ == len(gb.classes_) * np.bincount(y).min()
    assert {b.label for b in balls} == set(gb.classes_)


def overlapping_pairs(balls):
    return [(a, b) for i, a in enumerate(balls) for b in balls[i + 1:] if a.label != b.label
            and np.linalg.norm(a.center - b.center) < a.radius + b.radius]


def test_balls_on_separated_blobs(fitted):
    gb, X, y = fitted
    assert_ball_invariants(gb, y)
    assert gb.n_overlap_rounds_ < gb.max_overlap_rounds and gb.n_overlaps_ == 0
    assert overlapping_pairs(gb.balls_) == []
    counts = np.bincount([list(gb.classes_).index(b.label) for b in gb.balls_])
    assert counts.min() >= gb.min_balls_per_class
    assert gb.classes_.tolist() == [0, 1, 2, 3] and gb.n_features_in_ == 2


def test_balls_on_overlapping_blobs():
    X, y = blobs(std=4.0)
    gb = GranularBallDiscriminator(random_state=0).fit(X, y)
    assert_ball_invariants(gb, y)
    assert gb.n_overlaps_ == len(overlapping_pairs(gb.balls_))
    assert gb.n_overlap_rounds_ >= 1  # this data needs overlap splits ...
    assert gb.n_overlap_rounds_ < gb.max_overlap_rounds and gb.n_overlaps_ == 0  # ... and they suffice


def test_max_balls_per_class_caps_and_is_seeded():
    X, y = blobs(std=4.0)
    gb = GranularBallDiscriminator(max_balls_per_class=4, random_state=0).fit(X, y)
    again = GranularBallDiscriminator(max_balls_per_class=4, random_state=0).fit(X, y)
    assert np.bincount(gb.ball_labels_).tolist() == [4, 4, 4, 4]
    assert np.array_equal(gb.ball_centers_, again.ball_centers_)
    assert all(b.purity >= gb.purity or b.size <= gb.min_samples for b in gb.balls_)


def test_check_estimator():
    check_estimator(GranularBallDiscriminator())


def test_check_estimator_ball_rule_only_fails_the_documented_check():
    check_estimator(GranularBallDiscriminator(rule="ball", n_estimators=10),
                    expected_failed_checks=BALL_RULE_EXPECTED_FAILED_CHECKS)


def test_save_load_round_trip_without_pickle(fitted, tmp_path):
    gb, X, _ = fitted
    path = tmp_path / "gb.skops"
    gb.save(path)
    assert zipfile.is_zipfile(path) and [p.name for p in tmp_path.iterdir()] == ["gb.skops"]
    untrusted = sio.get_untrusted_types(file=path)
    assert set(untrusted) <= FOREST_TYPES | {"styleshot.discriminator.granular_ball.GranularBallDiscriminator"}
    with pytest.raises(sio.exceptions.UntrustedTypesFoundException):
        sio.load(path)  # nothing is trusted implicitly
    loaded = GranularBallDiscriminator.load(path)
    assert np.array_equal(loaded.predict_proba(X), gb.predict_proba(X))
    assert np.array_equal(loaded.transform(X), gb.transform(X))
    assert np.array_equal(loaded.predict(X), gb.predict(X))
    assert loaded.get_params() == gb.get_params()


def test_load_refuses_other_objects(tmp_path):
    path = tmp_path / "other.skops"
    sio.dump(StandardScaler().fit([[0.0], [1.0]]), path)
    with pytest.raises(ValueError, match="not a GranularBallDiscriminator"):
        GranularBallDiscriminator.load(path)


@pytest.mark.parametrize("style_vector", ["inverse_distance", "forest", "blend", "softmin"])
def test_transform_is_on_the_simplex_and_peaks_on_the_true_class(style_vector):
    X, y = blobs()
    Xt, yt = blobs(n=200, seed=1)
    gb = GranularBallDiscriminator(style_vector=style_vector, random_state=0).fit(X, y)
    z = gb.transform(Xt)
    assert z.shape == (len(Xt), 4) and (z >= 0).all() and np.allclose(z.sum(axis=1), 1.0)
    assert (z.argmax(axis=1) == yt).mean() > 0.9


def test_the_softmin_style_vector_is_continuous_where_the_forest_steps():
    """style_vector="softmin": its argmax is the ball rule's label, its temperature is fitted (not the
    grid's edge), and along a path between two classes it moves in small steps while the forest's
    probabilities jump."""
    X, y = blobs(std=2.0)
    soft = GranularBallDiscriminator(style_vector="softmin", rule="ball", random_state=0).fit(X, y)
    assert soft.temperature_ not in (0.01, 10.0)
    np.testing.assert_array_equal(soft.classes_[soft.transform(X).argmax(1)], soft.predict(X))
    path = np.linspace(CENTERS[0], CENTERS[1], 2001)
    z_soft, z_forest = soft.transform(path), soft.predict_proba(path)
    assert np.abs(np.diff(z_soft, axis=0)).max() < 0.05
    assert np.abs(np.diff(z_forest, axis=0)).max() > 0.1
    assert z_soft[0].argmax() == 0 and z_soft[-1].argmax() == 1
    flat = GranularBallDiscriminator(style_vector="softmin", temperature_scale=4.0, random_state=0).fit(X, y)
    assert np.isclose(flat.temperature_, 4 * soft.temperature_)
    assert np.abs(np.diff(flat.transform(path), axis=0)).max() < np.abs(np.diff(z_soft, axis=0)).max()


def test_errors_are_clear_value_errors(fitted):
    gb, X, y = fitted
    bad = X.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN or infinity"):
        GranularBallDiscriminator().fit(bad, y)
    bad[3, 1] = np.inf
    for method in (gb.predict, gb.predict_proba, gb.transform):
        with pytest.raises(ValueError, match="NaN or infinity"):
            method(bad)
    with pytest.raises(ValueError, match="at least two classes to fit, got one class"):
        GranularBallDiscriminator().fit(X, np.zeros(len(X)))
    lonely = y.copy()
    lonely[0] = 9
    with pytest.raises(ValueError, match="Class 9 has too few samples to form a ball"):
        GranularBallDiscriminator().fit(X, lonely)
    for method in (gb.predict, gb.transform):
        with pytest.raises(ValueError, match="X has 3 features, but GranularBallDiscriminator is expecting 2"):
            method(np.hstack([X, X[:, :1]]))
    with pytest.raises(ValueError, match="rule must be 'forest' or 'ball'"):
        GranularBallDiscriminator(rule="nearest").fit(X, y)
    with pytest.raises(ValueError, match="temperature_scale must be a number above 0, got 0"):
        GranularBallDiscriminator(temperature_scale=0).fit(X, y)


def cv_accuracies(X, y):
    """5-fold CV accuracy of both rules (one fit per fold) and of an untuned kNN, all standardised."""
    acc = {"forest": [], "ball": [], "knn": []}
    for train, test in StratifiedKFold(5, shuffle=True, random_state=0).split(X, y):
        gb = make_pipeline(StandardScaler(), GranularBallDiscriminator(random_state=0)).fit(X[train], y[train])
        for rule in ("forest", "ball"):
            gb.set_params(granularballdiscriminator__rule=rule)
            acc[rule].append((gb.predict(X[test]) == y[test]).mean())
        knn = make_pipeline(StandardScaler(), KNeighborsClassifier()).fit(X[train], y[train])
        acc["knn"].append((knn.predict(X[test]) == y[test]).mean())
    return {k: float(np.mean(v)) for k, v in acc.items()}


def test_competitive_with_knn():
    results = {name: cv_accuracies(*loader(return_X_y=True))
               for name, loader in [("iris", load_iris), ("wine", load_wine), ("breast_cancer", load_breast_cancer)]}
    for name, acc in results.items():
        print(f"{name}: GB forest {acc['forest']:.4f}  GB ball {acc['ball']:.4f}  kNN {acc['knn']:.4f}")
    default = GranularBallDiscriminator().rule
    assert all(acc[default] >= acc["knn"] - 0.05 for acc in results.values()), results
    other = "ball" if default == "forest" else "forest"
    assert np.mean([a[default] for a in results.values()]) >= np.mean([a[other] for a in results.values()])
