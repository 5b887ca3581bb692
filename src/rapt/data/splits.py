"""Deterministic splits by episode: steps of one episode never land in two splits."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from rapt.data.episodes import Episodes
from rapt.errors import DataError


class Split(NamedTuple):
    train: Episodes
    val: Episodes
    calib: Episodes


def split_indices(n: int, fractions: tuple[float, float, float], seed: int) -> list[np.ndarray]:
    """Shuffle ``range(n)`` with ``seed`` and cut it by ``fractions`` (each split non-empty)."""
    if len(fractions) != 3 or any(f <= 0 for f in fractions):
        raise DataError(f"split fractions {fractions} must be three positive numbers")
    if n < 3:
        raise DataError(f"need at least 3 episodes to split into train/val/calib, got {n}")
    frac = np.asarray(fractions, float) / float(sum(fractions))
    perm = np.random.default_rng(seed).permutation(n)
    counts = np.maximum(1, np.floor(frac * n).astype(int))
    counts[0] = n - counts[1:].sum()
    if counts[0] < 1:
        raise DataError(f"{n} episodes are too few for split fractions {fractions}")
    cuts = np.cumsum(counts)[:-1]
    return [np.sort(p) for p in np.split(perm, cuts)]


def split_episodes(
    episodes: Episodes, fractions: tuple[float, float, float] = (0.7, 0.15, 0.15), seed: int = 0
) -> Split:
    """Split into train / validation / calibration sets, the same for the same seed."""
    tr, va, ca = split_indices(len(episodes), fractions, seed)
    return Split(episodes.select(tr), episodes.select(va), episodes.select(ca))
