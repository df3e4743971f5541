"""Fitted discriminators compiled to torch tensor ops, for the once-per-env-step reward path.

sklearn's forest `predict_proba` costs milliseconds per call whatever the batch size (a Python loop
over trees plus input validation); `compile_discriminator(estimator)` gives a `CompiledDiscriminator`
whose `predict_proba`, `transform` and `predict` take a tensor X [B, F] and return what the estimator
returns, in a few dozen small torch ops.

The forest is flattened: all trees' nodes in one set of tensors with global ids, renumbered
breadth-first so that a right child is its left sibling + 1, so one step of every tree at once is
node = left_child[node] + (x[feature[node]] > threshold[node]); a leaf is its own left child with
threshold +inf, so a walk that reached it stays. The walk runs for the forest's max depth (stopping
early once no node moves), or for small B * nodes decides every node up front and then only chases
pointers. Like sklearn, X is cast to float32 and goes left when x <= threshold: each float64
threshold is stored as the largest float32 not above it, the same comparison for float32 x exactly.
Leaf values are normalised per leaf and summed over trees in sklearn's order (a cumulative sum), so
probabilities and argmax ties match. Ball distances are float64, expanded as sklearn expands them.

Inputs are assumed finite (the estimators reject NaN and infinity; this does not check).
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
import torch
from sklearn.exceptions import NotFittedError
from sklearn.utils.validation import check_is_fitted

from styleshot.discriminator.baselines import KMeansRFDiscriminator, RandomForestDiscriminator
from styleshot.discriminator.granular_ball import _EPS, GranularBallDiscriminator

SUPPORTED = (GranularBallDiscriminator, KMeansRFDiscriminator, RandomForestDiscriminator)
# Decide every node of every tree up front (a few ops over B * N elements, then one gather per
# level) while B * N is at most this; above it, gather only the B * T current nodes per level.
DENSE_LIMIT = 1 << 15
_EARLY_STOP_EVERY = 4  # levels between checks that some node still moves


def _float32_at_most(threshold):
    """The largest float32 <= each float64 threshold: float32 x <= t iff x <= this."""
    t32 = threshold.astype(np.float32)
    above = t32.astype(np.float64) > threshold
    t32[above] = np.nextafter(t32[above], np.float32(-np.inf))
    return t32


def _breadth_first(tree):
    """Old node ids of `tree` in breadth-first order, so that every right child is its left sibling + 1."""
    left, right = tree.children_left, tree.children_right
    order, frontier = [], np.array([0])
    while len(frontier):
        order.append(frontier)
        inner = frontier[left[frontier] >= 0]
        frontier = np.stack([left[inner], right[inner]], axis=1).ravel()
    return np.concatenate(order)


class CompiledForest:
    """A fitted RandomForestClassifier as flat node tensors; `proba(X)` is its predict_proba (float64).

    Nodes are renumbered breadth-first with global ids, so one step is next = left_child[node] + go_right
    (a leaf's left child is itself and its threshold +inf: it never moves).
    """

    def __init__(self, forest):
        trees = [tree.tree_ for tree in forest.estimators_]
        n_classes = forest.n_classes_
        if any(t.n_outputs != 1 or t.value.shape[2] != n_classes for t in trees):
            raise ValueError("compile_discriminator needs single-output trees that all see the forest's classes.")
        offsets = np.cumsum([0] + [t.node_count for t in trees])
        feature, threshold, left_child, value = [], [], [], []
        for offset, t in zip(offsets, trees):
            order = _breadth_first(t)
            new_id = np.empty_like(order)
            new_id[order] = np.arange(len(order))
            left = t.children_left[order]
            leaf = left < 0
            feature.append(np.where(leaf, 0, t.feature[order]))
            threshold.append(_float32_at_most(np.where(leaf, np.inf, t.threshold[order])))
            left_child.append(offset + np.where(leaf, np.arange(len(order)), new_id[left]))
            v = t.value[order, 0, :]  # fractions since sklearn 1.4, counts before: normalise as predict_proba
            total = v.sum(axis=1, keepdims=True)
            total[total == 0.0] = 1.0
            value.append(v / total)
        if offsets[-1] >= np.iinfo(np.int32).max:
            raise ValueError(f"compile_discriminator handles forests of fewer than 2**31 nodes, got {offsets[-1]}.")
        # int32 ids and features (index_select takes them): smaller tables, fewer cache misses per level
        self.feature = torch.as_tensor(np.concatenate(feature), dtype=torch.int32)
        self.threshold = torch.as_tensor(np.concatenate(threshold))  # float32
        self.left_child = torch.as_tensor(np.concatenate(left_child), dtype=torch.int32)
        self.value = torch.as_tensor(np.concatenate(value))  # [N, C] float64
        self.roots = torch.as_tensor(offsets[:-1], dtype=torch.int32)
        self.depth = max(t.max_depth for t in trees)
        self.n_nodes, self.n_trees = len(self.feature), len(trees)

    def leaves(self, X):
        """Leaf ids [B, T] that each row of float32 X [B, F] reaches in each tree."""
        B, n_features = X.shape
        if B * self.n_nodes <= DENSE_LIMIT:  # every node's next node for this X, then pointer chasing
            nxt = self._left_child_long + (X.index_select(1, self.feature) > self.threshold)
            node = self._roots_long.expand(B, -1)
            for _ in range(self.depth):
                node = nxt.gather(1, node)
            return node
        node, row_offsets = self._batch(B, n_features)
        X = X.reshape(-1)
        for level in range(1, self.depth + 1):  # gather the B * T current nodes only
            feature = self.feature.index_select(0, node)
            if row_offsets is not None:
                feature += row_offsets
            go_right = X.index_select(0, feature) > self.threshold.index_select(0, node)
            moved, node = node, self.left_child.index_select(0, node).add_(go_right)
            if level % _EARLY_STOP_EVERY == 0 and torch.equal(moved, node):
                break
        return node.view(B, -1)

    def _batch(self, B, n_features):
        """The roots for B rows, flat [B * T], and the rows' offsets into flat X (None for one row)."""
        if B == 1:
            return self.roots, None
        rows = torch.arange(B, dtype=torch.int32).repeat_interleave(self.n_trees)
        return self.roots.repeat(B), rows * n_features

    @cached_property
    def _left_child_long(self):
        return self.left_child.long()

    @cached_property
    def _roots_long(self):
        return self.roots.long()

    def proba(self, X):
        """Mean over trees of the normalised leaf values, summed in tree order as sklearn does."""
        node = self.leaves(X)
        per_tree = self.value.index_select(0, node.reshape(-1)).view(*node.shape, -1)
        return per_tree.cumsum(1)[:, -1] / self.n_trees


class CompiledDiscriminator:
    """A fitted discriminator's inference as torch ops: float32 X [B, F] in, tensors out.

    `predict_proba` and `transform` give float32 [B, C] (columns follow the estimator's `classes_`);
    `predict` gives int64 [B] indices into `classes_`.
    """

    def __init__(self, estimator):
        self.classes_ = estimator.classes_
        self.n_features_in_ = int(estimator.n_features_in_)
        if not np.array_equal(estimator.forest_.classes_, np.arange(len(self.classes_))):
            raise ValueError("compile_discriminator needs a forest fitted on every encoded class.")
        self.forest = CompiledForest(estimator.forest_)
        self.rule, self.style_vector = "forest", "forest"
        if isinstance(estimator, GranularBallDiscriminator):
            self.rule, self.style_vector = estimator.rule, estimator.style_vector
            centers = np.asarray(estimator.ball_centers_, dtype=np.float64)
            self.centers_t = torch.as_tensor(centers.T.copy())  # [F, M]
            self.centers_sq = torch.as_tensor(np.einsum("ij,ij->i", centers, centers))  # sklearn's row_norms
            self.radii_norm = torch.as_tensor(estimator.ball_radii_norm_, dtype=torch.float64)
            self.radius_scale = float(estimator.radius_scale_)
            self.ball_labels = torch.as_tensor(estimator.ball_labels_, dtype=torch.long)
            self.class_balls = self._class_balls(estimator.ball_labels_, len(self.classes_))
            self.temperature = getattr(estimator, "temperature_", None)  # style_vector="softmin"

    @staticmethod
    def _class_balls(labels, n_classes):
        """[C, K] ball indices per class, padded by repeating the class's first ball (a max ignores it)."""
        per_class = [np.flatnonzero(labels == c) for c in range(n_classes)]
        if any(len(balls) == 0 for balls in per_class):
            return None  # transform with inverse distances is undefined then, as in the estimator
        k = max(len(balls) for balls in per_class)
        return torch.as_tensor(np.stack([np.pad(b, (0, k - len(b)), mode="edge") for b in per_class]))

    def _validated(self, X):
        X = torch.as_tensor(X, dtype=torch.float32)
        if X.ndim != 2 or X.shape[1] != self.n_features_in_:
            got = X.shape[1] if X.ndim == 2 else f"shape {tuple(X.shape)}"
            raise ValueError(f"X must have {self.n_features_in_} features per row (shape [B, "
                             f"{self.n_features_in_}]), got {got}.")
        return X

    def _distances(self, X, per_class=False):
        """Euclidean distances (float64) to the ball centers [B, M], or to each class's nearest ball [B, C].

        Expanded as sklearn's euclidean_distances: ||c||^2 - 2 x.c + ||x||^2, clipped at 0, square
        root (the per-class min is taken first: it commutes with adding ||x||^2 and the root).
        """
        X = X.double()
        sq = torch.addmm(self.centers_sq, X, self.centers_t, alpha=-2)
        if per_class:
            sq = sq.index_select(1, self.class_balls.view(-1)).view(len(X), *self.class_balls.shape).amin(-1)
        return sq.add_(X.square().sum(1, keepdim=True)).clamp_min_(0.0).sqrt_()

    def _inverse_distance(self, X):
        """Per class, the max of 1 / (||x - c|| + 1e-12) over its balls (= at its nearest ball), normalised."""
        if self.class_balls is None:
            raise ValueError("A class has no ball, so the inverse-distance style vector is undefined.")
        inverse = (self._distances(X, per_class=True) + _EPS).reciprocal_()
        return inverse / inverse.sum(1, keepdim=True)

    def _ball_scores(self, X):
        """The ball rule's score of every ball [B, M]: ||x - c|| / radius_scale_ - radius_norm."""
        return self._distances(X).div_(self.radius_scale).sub_(self.radii_norm)

    def _softmin(self, X):
        """Softmax over classes of minus each class's best ball-rule score, over the fitted temperature."""
        if self.class_balls is None:
            raise ValueError("A class has no ball, so the softmin style vector is undefined.")
        scores = self._ball_scores(X)
        per_class = scores.index_select(1, self.class_balls.view(-1)).view(len(X), *self.class_balls.shape).amin(-1)
        return torch.softmax(-per_class / self.temperature, dim=1)

    @torch.no_grad()
    def predict_proba(self, X):
        """The forest's class probabilities [B, C], float32."""
        return self.forest.proba(self._validated(X)).float()

    @torch.no_grad()
    def transform(self, X):
        """Style vectors [B, C] on the simplex, float32, as the estimator's `transform`."""
        X = self._validated(X)
        if self.style_vector == "forest":
            return self.forest.proba(X).float()
        if self.style_vector == "softmin":
            return self._softmin(X).float()
        style = self._inverse_distance(X)
        if self.style_vector == "blend":
            style = (style + self.forest.proba(X)) / 2
        return style.float()

    @torch.no_grad()
    def predict(self, X):
        """Indices [B] into `classes_`: the forest's argmax, or (rule="ball") the label of the ball
        minimising ||x - c|| / radius_scale_ - radius_norm."""
        X = self._validated(X)
        if self.rule == "ball":
            return self.ball_labels.index_select(0, self._ball_scores(X).argmin(1))
        return self.forest.proba(X).argmax(1)


def compile_discriminator(estimator) -> CompiledDiscriminator:
    """The fitted GranularBall, KMeansRF or RandomForest discriminator `estimator`, as torch ops."""
    if not isinstance(estimator, SUPPORTED):
        raise ValueError(f"compile_discriminator supports {', '.join(c.__name__ for c in SUPPORTED)}, "
                         f"got {type(estimator).__name__}.")
    try:
        check_is_fitted(estimator)
    except NotFittedError:
        raise ValueError(f"This {type(estimator).__name__} is not fitted, so it cannot be compiled.") from None
    return CompiledDiscriminator(estimator)
