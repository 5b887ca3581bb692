"""Splits are deterministic and by episode; normalisation floors constant dimensions."""

from __future__ import annotations

import numpy as np

from rapt.data import Normalizer, split_episodes
from rapt.data.synthetic import generate_oscillators


def test_split_is_deterministic_and_disjoint():
    eps = generate_oscillators(20, 1.0, seed=0)
    a, b = split_episodes(eps, seed=3), split_episodes(eps, seed=3)
    ids = lambda s: [tuple(m["seed"]) for m in s.meta]  # noqa: E731
    assert [ids(x) for x in a] == [ids(x) for x in b]
    all_ids = ids(a.train) + ids(a.val) + ids(a.calib)
    assert len(all_ids) == len(set(all_ids)) == 20
    assert ids(split_episodes(eps, seed=4).train) != ids(a.train)


def test_constant_dimension_gets_a_finite_floor():
    x = np.c_[np.random.default_rng(0).normal(size=100), np.full(100, 2.0)]
    norm = Normalizer.fit([x])
    assert norm.std[1] > 0 and np.isfinite(norm(x)).all()
    np.testing.assert_allclose(norm(x)[:, 0].std(), 1.0, rtol=1e-5)
