"""Saving discriminators without pickle: skops files, written atomically, loaded trusting only our types."""

from __future__ import annotations

import skops.io as sio
from sklearn.utils.validation import check_is_fitted

from styleshot.atomic import atomic_path

# The sklearn types a fitted discriminator holds that skops does not trust by default.
FOREST_TYPES = frozenset({
    "sklearn.ensemble._forest.RandomForestClassifier",
    "sklearn.tree._classes.DecisionTreeClassifier",
    "sklearn.tree._tree.Tree",
})


class SkopsPersistence:
    """`save(path)` / `cls.load(path)` for a fitted estimator whose only extra types are forests."""

    def save(self, path):
        """Write the fitted model to `path` with skops, atomically (temp file + os.replace)."""
        check_is_fitted(self)
        with atomic_path(path) as tmp:
            sio.dump(self, tmp)

    @classmethod
    def load(cls, path):
        """Read a model written by `save`, trusting only the types `save` writes."""
        untrusted = sio.get_untrusted_types(file=path)
        unknown = sorted(set(untrusted) - FOREST_TYPES - {f"{cls.__module__}.{cls.__qualname__}"})
        if unknown:
            raise ValueError(f"{path} holds types a {cls.__name__} never saves ({', '.join(unknown)}).")
        model = sio.load(path, trusted=untrusted)
        if not isinstance(model, cls):
            raise ValueError(f"{path} holds a {type(model).__name__}, not a {cls.__name__}.")
        return model
