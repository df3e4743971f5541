"""The two baselines of the paper's Table 1, with GranularBallDiscriminator's interface, and a registry.

- `KMeansRFDiscriminator`: per class, KMeans prototypes of that class's samples, then a random forest
  fitted on the prototypes and their class labels (granular balls without the purity, overlap and
  balancing rules).
- `RandomForestDiscriminator`: a random forest on all samples.

Both give `transform` = the forest's class probabilities (a style vector on the simplex, one column
per class), save with skops atomically and load trusting only the types they write. Both pass
sklearn's check_estimator with no expected failures (check_array_api_input skips itself unless
SCIPY_ARRAY_API is set).
"""

from __future__ import annotations

import numpy as np
from sklearn.cluster import KMeans
from sklearn.ensemble import RandomForestClassifier
from sklearn.utils import check_random_state

from styleshot.discriminator.base import ForestDiscriminator
from styleshot.discriminator.granular_ball import _N_INIT, GranularBallDiscriminator

def _seed(rng):
    return rng.randint(np.iinfo(np.int32).max)


class _ForestDiscriminator(ForestDiscriminator):
    """Inference all through `forest_`: predict is its argmax, transform its probabilities."""

    def predict(self, X):
        """The forest's argmax, in the original label space."""
        proba = self.predict_proba(X)
        return self.classes_[proba.argmax(axis=1)]

    def transform(self, X):
        """Latent style vectors on the simplex: the forest's class probabilities."""
        return self.predict_proba(X)


class KMeansRFDiscriminator(_ForestDiscriminator):
    """KMeans prototypes per class, then a random forest on the prototypes (Table 1 baseline).

    Parameters
    ----------
    n_prototypes_per_class : int, default=8
        KMeans clusters per class; a class gets k = min(n_prototypes_per_class, distinct samples of
        that class) prototypes (the cluster centers).
    n_estimators : int, default=100
        Trees of the random forest fitted on the prototypes.
    random_state : int, RandomState or None, default=None
        Seeds every KMeans and the forest.

    Attributes
    ----------
    classes_, n_features_in_ : the usual sklearn attributes.
    prototypes_ : ndarray (n_prototypes, n_features), the cluster centers of all classes.
    prototype_labels_ : ndarray (n_prototypes,), their labels as indices into `classes_`.
    forest_ : the RandomForestClassifier fitted on the prototypes.
    """

    def __init__(self, n_prototypes_per_class=8, n_estimators=100, random_state=None):
        self.n_prototypes_per_class = n_prototypes_per_class
        self.n_estimators = n_estimators
        self.random_state = random_state

    def fit(self, X, y):
        """Fit KMeans prototypes per class and the forest on them."""
        X, y = self._validated_fit(X, y)
        if self.n_prototypes_per_class < 1:
            raise ValueError(f"n_prototypes_per_class must be at least 1, got {self.n_prototypes_per_class!r}.")
        rng = check_random_state(self.random_state)
        prototypes, labels = [], []
        for c in range(len(self.classes_)):
            Xc = X[y == c]
            # Distinct rows, not samples: KMeans cannot place more centers than distinct points.
            k = min(self.n_prototypes_per_class, len(np.unique(Xc, axis=0)))
            if k == 1:
                centers = Xc.mean(axis=0, keepdims=True)
            else:
                centers = KMeans(n_clusters=k, n_init=_N_INIT, random_state=_seed(rng)).fit(Xc).cluster_centers_
            prototypes.append(centers.astype(np.float64))
            labels.append(np.full(len(centers), c))
        self.prototypes_ = np.concatenate(prototypes)
        self.prototype_labels_ = np.concatenate(labels)
        self.forest_ = RandomForestClassifier(n_estimators=self.n_estimators, random_state=_seed(rng))
        self.forest_.fit(self.prototypes_, self.prototype_labels_)
        return self


class RandomForestDiscriminator(_ForestDiscriminator):
    """A random forest on all samples (Table 1 baseline).

    Parameters
    ----------
    n_estimators : int, default=100
    max_depth : int or None, default=None
    random_state : int, RandomState or None, default=None
        Passed to the forest.

    Attributes
    ----------
    classes_, n_features_in_ : the usual sklearn attributes.
    forest_ : the fitted RandomForestClassifier (labels as indices into `classes_`).
    """

    def __init__(self, n_estimators=100, max_depth=None, random_state=None):
        self.n_estimators = n_estimators
        self.max_depth = max_depth
        self.random_state = random_state

    def fit(self, X, y):
        """Fit the forest on (X, y)."""
        X, y = self._validated_fit(X, y)
        self.forest_ = RandomForestClassifier(n_estimators=self.n_estimators, max_depth=self.max_depth,
                                              random_state=self.random_state)
        self.forest_.fit(X, y)
        return self


DISCRIMINATORS = {
    "granular_ball": GranularBallDiscriminator,
    "kmeans_rf": KMeansRFDiscriminator,
    "random_forest": RandomForestDiscriminator,
}


def make_discriminator(name: str, **params):
    """A new discriminator from `DISCRIMINATORS` by name, with `params` passed to its constructor."""
    if name not in DISCRIMINATORS:
        raise ValueError(f"Unknown discriminator {name!r}: expected one of {', '.join(DISCRIMINATORS)}.")
    return DISCRIMINATORS[name](**params)
