"""What every style discriminator shares: input validation, the forest's `predict_proba`, skops I/O."""

from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin, TransformerMixin
from sklearn.utils.multiclass import check_classification_targets
from sklearn.utils.validation import check_is_fitted, validate_data

from styleshot.discriminator.persistence import SkopsPersistence


class ForestDiscriminator(ClassifierMixin, TransformerMixin, SkopsPersistence, BaseEstimator):
    """Base of the discriminators whose probabilities come from a fitted `forest_` (encoded labels)."""

    def _validated_fit(self, X, y):
        """Validated X and encoded y; sets `classes_` and `n_features_in_`."""
        X, y = validate_data(self, X, y, ensure_all_finite=False)
        self._check_finite(X)
        check_classification_targets(y)
        self.classes_, y = np.unique(y, return_inverse=True)
        if len(self.classes_) < 2:
            raise ValueError(f"{type(self).__name__} needs at least two classes to fit, got one class.")
        return X, y

    def _check_finite(self, X):
        if not np.isfinite(X).all():
            raise ValueError(f"Input contains NaN or infinity, but {type(self).__name__} needs finite features.")

    def _validated(self, X):
        check_is_fitted(self)
        X = validate_data(self, X, reset=False, ensure_all_finite=False)
        self._check_finite(X)
        return X

    def predict_proba(self, X):
        """The forest's class probabilities (columns follow `classes_`)."""
        X = self._validated(X)
        return self.forest_.predict_proba(X)
