"""Style-vector resolution against the env's style list."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import compose_cfg
from styleshot import StyleshotError
from styleshot.styles import resolve_target

HOPPER = ["smooth", "energy", "posture", "speed"]


def target(*overrides):
    cfg = compose_cfg(list(overrides))
    return resolve_target(cfg.style, cfg.env.styles)


def test_pair_is_two_one_hots_normalised():
    z = target("style=mix_0011")
    assert np.allclose(z, [0, 0, 1 / math.sqrt(2), 1 / math.sqrt(2)])


@pytest.mark.parametrize("i,name", list(enumerate(HOPPER)))
def test_single_and_named_styles_use_095_005(i, name):
    raw = np.full(4, 0.05)
    raw[i] = 0.95
    expected = raw / np.linalg.norm(raw)
    bits = "".join("1" if j == i else "0" for j in range(4))
    assert np.allclose(target(f"style=mix_{bits}"), expected)
    assert np.allclose(target(f"style={name}"), expected)
    assert int(np.argmax(target(f"style={name}"))) == i


def test_all_ten_mix_patterns_exist_and_are_unit_norm():
    pats = ["1000", "0100", "0010", "0001", "1100", "1010", "1001", "0110", "0101", "0011"]
    for p in pats:
        z = target(f"style=mix_{p}")
        assert np.isclose(np.linalg.norm(z), 1.0)
        assert [int(x > 0.5) for x in z / z.max()] == [int(c) for c in p]


def test_vector_style_is_normalised():
    z = target("style=vector", "style.vector=[0.2,0.3,0.8,0.3]")
    assert np.allclose(z, np.array([0.2, 0.3, 0.8, 0.3]) / np.linalg.norm([0.2, 0.3, 0.8, 0.3]))


def test_other_envs_style_name_is_a_clear_error():
    with pytest.raises(StyleshotError, match="Unknown style 'selfish'.*smooth, energy, posture, speed"):
        target("style=selfish")


@pytest.mark.parametrize("vec,msg", [("[1,0,0]", "has 3 entries but this env has 4"),
                                     ("[0,0,0,0]", "all zeros"),
                                     ("[1,-1,0,0]", "non-negative")])
def test_bad_vectors_are_clear_errors(vec, msg):
    with pytest.raises(StyleshotError, match=msg):
        target("style=vector", f"style.vector={vec}")


def test_the_unseen_random_vectors_are_fixed_by_index_and_distinct_and_non_negative_unit_vectors():
    """style=random (§4.4's unseen vectors): the same index (and pipeline seed) gives the same vector, another
    index another; every one has non-negative entries and unit L2 norm, like every target (§3.1)."""
    from styleshot.styles import target_vector

    def vector(*overrides):
        return target_vector(compose_cfg(["style=random", *overrides]), None)[0]

    vectors = np.array([vector(f"style.index={i}") for i in range(20)])
    assert np.array_equal(vectors[3], vector("style.index=3"))
    assert len({tuple(v) for v in vectors}) == 20
    assert (vectors >= 0).all() and np.allclose(np.linalg.norm(vectors, axis=1), 1.0)
    assert not np.array_equal(vectors[3], vector("style.index=3", "pipeline.seed=56"))
