"""Per-dimension normalisation statistics fitted on training data."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rapt.errors import DataError


@dataclass(frozen=True)
class Normalizer:
    """``z = (x - mean) / std`` with ``std`` floored so constant dimensions stay finite.

    mean, std: (D,) float32.
    """

    mean: np.ndarray
    std: np.ndarray

    @staticmethod
    def fit(arrays: list[np.ndarray], min_std: float = 1e-3, rel_floor: float = 1e-3) -> Normalizer:
        """Statistics over all steps of ``arrays`` (each (T_i, D)).

        The floor is ``max(min_std, rel_floor * scale)`` with ``scale`` the dimension's mean
        absolute value: a dimension that never moved in training gets a small but finite spread.
        """
        if not arrays:
            raise DataError("Normalizer.fit: no arrays given")
        x = np.concatenate([np.asarray(a, np.float64) for a in arrays], axis=0)
        if not np.isfinite(x).all():
            raise DataError("Normalizer.fit: training data has NaN/Inf; clean it first")
        mean = x.mean(axis=0)
        std = x.std(axis=0)
        floor = np.maximum(min_std, rel_floor * np.abs(x).mean(axis=0))
        return Normalizer(mean.astype(np.float32), np.maximum(std, floor).astype(np.float32))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return ((x - self.mean) / self.std).astype(np.float32)

    def inverse(self, z: np.ndarray) -> np.ndarray:
        return (z * self.std + self.mean).astype(np.float32)

    @property
    def dim(self) -> int:
        return int(self.mean.shape[0])
