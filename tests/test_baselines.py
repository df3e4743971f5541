"""Table 1 baselines (KMeans+RF, plain RF) and the discriminator registry."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.datasets import make_blobs
from sklearn.model_selection import train_test_split
from sklearn.utils.estimator_checks import check_estimator

from styleshot.discriminator import (
    DISCRIMINATORS,
    GranularBallDiscriminator,
    KMeansRFDiscriminator,
    RandomForestDiscriminator,
    make_discriminator,
)

BASELINES = [KMeansRFDiscriminator, RandomForestDiscriminator]


@pytest.fixture(scope="module")
def blobs():
    X, y = make_blobs(n_samples=400, centers=4, cluster_std=1.0, center_box=(-20, 20), random_state=0)
    return train_test_split(X, y, test_size=0.25, stratify=y, random_state=0)


@pytest.mark.parametrize("cls", BASELINES)
def test_check_estimator(cls):
    check_estimator(cls(n_estimators=20))


@pytest.mark.parametrize("cls", BASELINES)
def test_blobs_accuracy_and_simplex(cls, blobs):
    X_tr, X_te, y_tr, y_te = blobs
    model = cls(random_state=0).fit(X_tr, y_tr)
    assert model.score(X_te, y_te) > 0.9
    style = model.transform(X_te)
    assert style.shape == (len(X_te), 4)
    assert (style >= 0).all()
    np.testing.assert_allclose(style.sum(axis=1), 1.0)


def test_kmeans_rf_prototypes(blobs):
    X_tr, _, y_tr, _ = blobs
    model = KMeansRFDiscriminator(n_prototypes_per_class=5, random_state=0).fit(X_tr, y_tr)
    assert model.prototypes_.shape == (20, 2)
    np.testing.assert_array_equal(np.bincount(model.prototype_labels_), [5, 5, 5, 5])
    # A class with fewer samples than n_prototypes_per_class gets one prototype per sample.
    X = np.array([[0.0, 0.0], [1.0, 0.0], [10.0, 10.0], [11.0, 10.0], [12.0, 10.0]])
    small = KMeansRFDiscriminator(random_state=0).fit(X, [0, 0, 1, 1, 1])
    np.testing.assert_array_equal(np.bincount(small.prototype_labels_), [2, 3])


@pytest.mark.parametrize("name", sorted(DISCRIMINATORS))
def test_save_load_round_trip(name, blobs, tmp_path):
    X_tr, X_te, y_tr, _ = blobs
    model = make_discriminator(name, n_estimators=20, random_state=0).fit(X_tr, y_tr)
    path = tmp_path / f"{name}.skops"
    model.save(path)
    loaded = DISCRIMINATORS[name].load(path)
    assert type(loaded) is type(model)
    np.testing.assert_array_equal(loaded.predict_proba(X_te), model.predict_proba(X_te))
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temp file left behind


def test_load_rejects_another_discriminator(blobs, tmp_path):
    X_tr, _, y_tr, _ = blobs
    path = tmp_path / "rf.skops"
    RandomForestDiscriminator(n_estimators=5, random_state=0).fit(X_tr, y_tr).save(path)
    with pytest.raises(ValueError, match="never saves"):
        KMeansRFDiscriminator.load(path)


def test_registry():
    assert DISCRIMINATORS == {"granular_ball": GranularBallDiscriminator,
                              "kmeans_rf": KMeansRFDiscriminator,
                              "random_forest": RandomForestDiscriminator}
    model = make_discriminator("kmeans_rf", n_prototypes_per_class=3)
    assert isinstance(model, KMeansRFDiscriminator) and model.n_prototypes_per_class == 3


def test_make_discriminator_unknown_name():
    with pytest.raises(ValueError) as err:
        make_discriminator("x")
    assert str(err.value) == "Unknown discriminator 'x': expected one of granular_ball, kmeans_rf, random_forest."


@pytest.mark.parametrize("cls", BASELINES)
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_input_raises(cls, bad, blobs):
    X_tr, X_te, y_tr, _ = blobs
    X_bad = X_tr.copy()
    X_bad[3, 1] = bad
    with pytest.raises(ValueError, match="NaN or infinity"):
        cls(n_estimators=5).fit(X_bad, y_tr)
    model = cls(n_estimators=5, random_state=0).fit(X_tr, y_tr)
    X_bad = X_te.copy()
    X_bad[0, 0] = bad
    for method in (model.predict, model.predict_proba, model.transform):
        with pytest.raises(ValueError, match="NaN or infinity"):
            method(X_bad)


@pytest.mark.parametrize("cls", BASELINES)
def test_single_class_and_wrong_width(cls, blobs):
    X_tr, X_te, y_tr, _ = blobs
    with pytest.raises(ValueError, match="needs at least two classes to fit, got one class"):
        cls().fit(X_tr, np.zeros(len(X_tr)))
    model = cls(n_estimators=5, random_state=0).fit(X_tr, y_tr)
    with pytest.raises(ValueError, match="X has 3 features, but .* is expecting 2 features"):
        model.predict(np.c_[X_te, X_te[:, :1]])
