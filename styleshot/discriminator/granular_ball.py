"""Granular-ball style discriminator: the paper's Algorithm 1 (TrainGranularModel).

The training set is balanced, covered by "granular balls" (KMeans-split until each ball is pure
enough or small), cross-label overlaps are split away, each class gets a bounded number of balls,
and a random forest is fitted on the ball centers (Alg. 1, line 24). A ball is its members' mean
(center), their MEAN distance to it (radius, floored at 1e-12 so singletons stay positive), its
majority label and its size.

Radii come in two units. `radius` (raw, feature units) is what the overlap test
||c_i - c_j|| < r_i + r_j compares with center distances. `radius_norm` = radius / median raw
radius (`radius_scale_`) is what the ball rule uses: it scores ||x - c|| / radius_scale_ - radius_norm,
i.e. both terms in median-radius units (the same argmin as ||x - c|| - radius).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sklearn.cluster import KMeans
from sklearn.ensemble import RandomForestClassifier
from sklearn.metrics import euclidean_distances
from sklearn.utils import check_random_state
from sklearn.utils.validation import check_is_fitted

from styleshot.discriminator.base import ForestDiscriminator

_EPS = 1e-12  # radius floor and inverse-distance offset
_N_INIT = 3  # KMeans restarts per split: small and fixed, seeded from random_state
_MAX_SPLIT_ROUNDS = 100  # safety cap on generation rounds (each round that changes anything adds a ball)
_TEMPERATURES = np.geomspace(0.01, 10.0, 31)  # the "softmin" temperatures tried at fit (ball-rule score units)

# check_estimator's `expected_failed_checks` for rule="ball" (rule="forest" needs none): that check
# asserts predict == argmax(predict_proba), and with rule="ball" predict is the ball rule while
# predict_proba stays the forest's (a few points near class borders disagree).
BALL_RULE_EXPECTED_FAILED_CHECKS = {
    "check_classifiers_train": "rule='ball' predicts by ball, predict_proba is the forest's.",
}


@dataclass(frozen=True)
class Ball:
    """One granular ball: `radius` in feature units, `radius_norm` in median-radius units."""

    center: np.ndarray
    radius: float
    radius_norm: float
    label: object
    size: int
    purity: float


def _majority(labels, n_classes):
    return int(np.bincount(labels, minlength=n_classes).argmax())


def _purity(labels):
    return np.bincount(labels).max() / len(labels)


class GranularBallDiscriminator(ForestDiscriminator):
    """Granular-ball classifier whose `transform` gives a latent style vector on the simplex.

    Parameters
    ----------
    purity : float, default=0.95
        A ball is split while its majority-label fraction is below this and it holds more than
        `min_samples` samples.
    min_samples : int, default=8
        Balls this small are never split for purity.
    max_overlap_rounds : int, default=10
        Rounds of splitting the larger of two overlapping balls of different labels (KMeans with
        k = max(2, labels in the ball)); balls of fewer than 2 samples are never split.
    min_balls_per_class, max_balls_per_class : int, default=4 and None
        Each class's ball count is raised to `min_balls_per_class` by KMeans-splitting its largest
        ball (a class with no ball at all gets balls from KMeans over its own samples, whose members
        then also sit in their host balls), and capped at `max_balls_per_class` by a seeded random
        choice (None: no cap), after the purity rule has run again on the raised balls. 4, not 2:
        a forest on 2 centers per class is coarse (sklearn's two-blob training check, 10 seeds:
        accuracy 0.865-0.97, mean 0.925, with 2; 0.96-0.98, mean 0.97, with 4).
    n_estimators : int, default=100
        Trees of the random forest fitted on the ball centers.
    rule : {"forest", "ball"}, default="forest"
        What `predict` uses: the forest (argmax of `predict_proba`), or the label of the ball
        minimising ||x - c|| / radius_scale_ - radius_norm. "forest" is the default: in 5-fold CV on
        standardised iris, wine, breast cancer and digits it scored 0.967/0.966/0.954/0.966 against
        0.953/0.967/0.951/0.954 for "ball" (mean 0.963 vs 0.956; see tests/test_granular_ball.py).
    style_vector : {"inverse_distance", "forest", "blend", "softmin"}, default="blend"
        What `transform` returns: per class, the MAX of 1 / (||x - c|| + 1e-12) over that class's
        balls (max, not sum, so a class is not favoured for having more balls), normalised to sum
        to 1; or the forest's probabilities; or the average of the two. "blend" is the default: its
        argmax was the most accurate of the three on the four datasets above (mean 0.968, against
        0.963 for "forest" and 0.947 for "inverse_distance"). "softmin": a softmax over classes of
        minus the ball rule's score (per class, the min over its balls of ||x - c|| / radius_scale_ -
        radius_norm) divided by `temperature_`, fitted at `fit` by the log loss on the balanced
        training set: continuous in x everywhere (the forest is piecewise constant), and its argmax
        is the ball rule's label.
    temperature_scale : float, default=1.0
        "softmin" uses the fitted temperature times this: above 1 a flatter ẑ whose slope reaches
        further from each class's balls.
    random_state : int, RandomState or None, default=None
        Seeds the class balancing, every KMeans split, the ball downsampling and the forest.

    Attributes
    ----------
    classes_, n_features_in_ : the usual sklearn attributes.
    balls_ : list of Ball (label in the original label space).
    ball_centers_, ball_radii_, ball_radii_norm_, ball_labels_, ball_sizes_, ball_purities_ :
        the balls as arrays (`ball_labels_` indexes `classes_`).
    radius_scale_ : float, the median raw radius.
    temperature_ : float, the "softmin" style vector's temperature: the fitted one (whatever style_vector
        is) times `temperature_scale`.
    n_balanced_samples_ : int, size of the class-balanced training set.
    n_overlap_rounds_, n_overlaps_ : overlap-split rounds run, and different-label overlapping pairs
        left among the final balls.
    forest_ : the RandomForestClassifier fitted on the ball centers.

    Notes
    -----
    check_estimator passes with no expected failures when `rule="forest"`. With `rule="ball"`,
    check_classifiers_train fails by design: `predict` then no longer equals the argmax of
    `predict_proba` (the forest's); pass `BALL_RULE_EXPECTED_FAILED_CHECKS` for that setting.
    check_array_api_input skips itself unless SCIPY_ARRAY_API is set (no array-API support here).
    The mixins come before BaseEstimator, as check_mixin_order requires; TransformerMixin is there
    because `transform` exists (sklearn requires the transformer tags then).
    """

    def __init__(self, purity=0.95, min_samples=8, max_overlap_rounds=10, min_balls_per_class=4,
                 max_balls_per_class=None, n_estimators=100, rule="forest",
                 style_vector="blend", temperature_scale=1.0, random_state=None):
        self.purity = purity
        self.min_samples = min_samples
        self.max_overlap_rounds = max_overlap_rounds
        self.min_balls_per_class = min_balls_per_class
        self.max_balls_per_class = max_balls_per_class
        self.n_estimators = n_estimators
        self.rule = rule
        self.style_vector = style_vector
        self.temperature_scale = temperature_scale
        self.random_state = random_state

    # ---------------------------------------------------------------- fit

    def fit(self, X, y):
        """Cover the class-balanced (X, y) with granular balls and fit the forest on their centers."""
        X, y = self._validated_fit(X, y)
        self._check_params()
        counts = np.bincount(y)
        if counts.min() < 2:
            raise ValueError(f"Class {self.classes_[counts.argmin()]} has too few samples to form a ball "
                             f"(it has {counts.min()}, at least 2 are needed).")
        rng = check_random_state(self.random_state)
        keep = np.sort(np.concatenate([rng.choice(np.flatnonzero(y == c), counts.min(), replace=False)
                                       for c in range(len(counts))]))
        Xb, yb = X[keep], y[keep]
        balls = self._generate(Xb, yb, [np.arange(len(yb))], rng)
        balls = self._resolve_overlap(Xb, yb, balls, rng)
        balls = self._balance(Xb, yb, balls, rng)

        centers, radii, labels = self._geometry(Xb, yb, balls)
        self.ball_centers_, self.ball_radii_, self.ball_labels_ = centers, radii, labels
        self.ball_sizes_ = np.array([len(idx) for idx in balls])
        self.ball_purities_ = np.array([_purity(yb[idx]) for idx in balls])
        self.radius_scale_ = float(np.median(radii))
        self.ball_radii_norm_ = radii / self.radius_scale_
        self.n_overlaps_ = len(self._overlapping_pairs(centers, radii, labels))
        self.n_balanced_samples_ = len(yb)
        self.forest_ = RandomForestClassifier(n_estimators=self.n_estimators,
                                              random_state=rng.randint(np.iinfo(np.int32).max))
        self.forest_.fit(centers, labels)
        self.temperature_ = self._fit_temperature(Xb, yb) * self.temperature_scale
        return self

    def _class_scores(self, X):
        """Per class, the ball rule's score of its nearest ball: min ||x - c|| / radius_scale_ - radius_norm
        (distances in float64: a sharp temperature magnifies float32's rounding)."""
        distances = euclidean_distances(np.asarray(X, np.float64), np.asarray(self.ball_centers_, np.float64))
        scores = distances / self.radius_scale_ - self.ball_radii_norm_
        return np.stack([scores[:, self.ball_labels_ == c].min(axis=1) for c in range(len(self.classes_))], axis=1)

    @staticmethod
    def _softmin(scores, temperature):
        logits = -scores / temperature
        logits -= logits.max(axis=1, keepdims=True)
        weights = np.exp(logits)
        return weights / weights.sum(axis=1, keepdims=True)

    def _fit_temperature(self, Xb, yb):
        """The temperature of `_TEMPERATURES` whose softmin has the lowest log loss on (Xb, yb)."""
        scores = self._class_scores(Xb)
        losses = [-np.log(self._softmin(scores, t)[np.arange(len(yb)), yb] + _EPS).mean() for t in _TEMPERATURES]
        return float(_TEMPERATURES[int(np.argmin(losses))])

    def _check_params(self):
        if not 0 < self.purity <= 1:
            raise ValueError(f"purity must be in (0, 1], got {self.purity!r}.")
        if self.min_balls_per_class < 1:
            raise ValueError(f"min_balls_per_class must be at least 1, got {self.min_balls_per_class!r}.")
        if self.max_balls_per_class is not None and self.max_balls_per_class < self.min_balls_per_class:
            raise ValueError("max_balls_per_class must be None or at least min_balls_per_class, "
                             f"got {self.max_balls_per_class!r}.")
        if self.rule not in ("forest", "ball"):
            raise ValueError(f"rule must be 'forest' or 'ball', got {self.rule!r}.")
        if not (isinstance(self.temperature_scale, (int, float)) and self.temperature_scale > 0):
            raise ValueError(f"temperature_scale must be a number above 0, got {self.temperature_scale!r}.")
        if self.style_vector not in ("inverse_distance", "forest", "blend", "softmin"):
            raise ValueError("style_vector must be 'inverse_distance', 'forest', 'blend' or 'softmin', "
                             f"got {self.style_vector!r}.")

    def _split(self, Xb, idx, k, rng):
        """`idx` split by KMeans into at most k non-empty parts ([idx] when it cannot be split)."""
        k = min(k, len(np.unique(Xb[idx], axis=0)))
        if k < 2:
            return [idx]
        km = KMeans(n_clusters=k, n_init=_N_INIT, random_state=rng.randint(np.iinfo(np.int32).max))
        assign = km.fit_predict(Xb[idx])
        return [part for part in (idx[assign == j] for j in range(k)) if len(part)]

    def _generate(self, Xb, yb, balls, rng):
        """GenBallsBalanced: split impure, large balls (k = labels present) until nothing changes."""
        for _ in range(_MAX_SPLIT_ROUNDS):
            new = []
            for idx in balls:
                if _purity(yb[idx]) < self.purity and len(idx) > self.min_samples:
                    new.extend(self._split(Xb, idx, len(np.unique(yb[idx])), rng))
                else:
                    new.append(idx)
            if len(new) == len(balls):
                break
            balls = new
        return balls

    def _geometry(self, Xb, yb, balls):
        """Centers (means), raw radii (mean member distance, floored) and encoded majority labels."""
        centers = np.array([Xb[idx].mean(axis=0) for idx in balls])
        radii = np.array([max(np.linalg.norm(Xb[idx] - c, axis=1).mean(), _EPS)
                          for idx, c in zip(balls, centers)])
        labels = np.array([_majority(yb[idx], len(self.classes_)) for idx in balls])
        return centers, radii, labels

    @staticmethod
    def _overlapping_pairs(centers, radii, labels):
        """Index pairs (i < j) of balls with different labels whose centers are closer than r_i + r_j."""
        close = euclidean_distances(centers) < radii[:, None] + radii[None, :]
        return np.argwhere(np.triu(close & (labels[:, None] != labels[None, :]), k=1))

    def _resolve_overlap(self, Xb, yb, balls, rng):
        """Split the larger ball (by size, then radius) of each cross-label overlap, for a few rounds.

        Sub-balls go through generation again, so the purity rule still holds after the splits.
        """
        self.n_overlap_rounds_ = 0
        for _ in range(self.max_overlap_rounds):
            centers, radii, labels = self._geometry(Xb, yb, balls)
            to_split = set()
            for pair in self._overlapping_pairs(centers, radii, labels):
                splittable = [b for b in pair if len(balls[b]) >= 2]
                if splittable:
                    to_split.add(max(splittable, key=lambda b: (len(balls[b]), radii[b])))
            if not to_split:
                break
            new = []
            for b, idx in enumerate(balls):
                k = max(2, len(np.unique(yb[idx])))
                new.extend(self._split(Xb, idx, k, rng) if b in to_split else [idx])
            self.n_overlap_rounds_ += 1
            if len(new) == len(balls):
                break
            balls = self._generate(Xb, yb, new, rng)
        return balls

    def _balance(self, Xb, yb, balls, rng):
        """Raise each class to min_balls_per_class balls, re-purify, give ball-less classes their own
        balls, then cap at max_balls_per_class."""
        n_classes = len(self.classes_)

        def owned(c):
            return [b for b, idx in enumerate(balls) if _majority(yb[idx], n_classes) == c]

        for c in range(n_classes):
            own, tried = owned(c), set()
            while len(own) < self.min_balls_per_class and set(own) - tried:
                b = max(set(own) - tried, key=lambda b: len(balls[b]))
                parts = self._split(Xb, balls[b], self.min_balls_per_class - len(own) + 1, rng)
                tried.add(b)
                balls[b] = parts[0]
                balls.extend(parts[1:])
                own = owned(c)
        balls = self._generate(Xb, yb, balls, rng)
        for c in range(n_classes):  # pure balls, so every class reaches the forest
            if not owned(c):
                balls.extend(self._split(Xb, np.flatnonzero(yb == c), self.min_balls_per_class, rng))
        if self.max_balls_per_class is None:
            return balls
        keep = set()
        for c in range(n_classes):
            own = owned(c)
            keep.update(rng.choice(own, min(len(own), self.max_balls_per_class), replace=False).tolist())
        return [idx for b, idx in enumerate(balls) if b in keep]

    # ---------------------------------------------------------------- inference

    @property
    def balls_(self):
        """The fitted balls as a list of Ball, labels in the original label space."""
        check_is_fitted(self)
        return [Ball(c, float(r), float(rn), self.classes_[lab], int(s), float(p)) for c, r, rn, lab, s, p
                in zip(self.ball_centers_, self.ball_radii_, self.ball_radii_norm_, self.ball_labels_,
                       self.ball_sizes_, self.ball_purities_)]

    def predict(self, X):
        """Labels by `rule`: the forest's argmax, or the ball minimising ||x - c|| / scale - radius_norm."""
        X = self._validated(X)
        if self.rule == "forest":
            return self.classes_[self.forest_.predict_proba(X).argmax(axis=1)]
        scores = euclidean_distances(X, self.ball_centers_) / self.radius_scale_ - self.ball_radii_norm_
        return self.classes_[self.ball_labels_[scores.argmin(axis=1)]]

    def transform(self, X):
        """Latent style vectors on the simplex, one column per class (see `style_vector`)."""
        X = self._validated(X)
        if self.style_vector == "forest":
            return self.forest_.predict_proba(X)
        if self.style_vector == "softmin":
            return self._softmin(self._class_scores(X), self.temperature_)
        inverse = 1.0 / (euclidean_distances(X, self.ball_centers_) + _EPS)
        per_class = np.stack([inverse[:, self.ball_labels_ == c].max(axis=1)
                              for c in range(len(self.classes_))], axis=1)
        style = per_class / per_class.sum(axis=1, keepdims=True)
        if self.style_vector == "blend":
            return (style + self.forest_.predict_proba(X)) / 2
        return style
