"""Tail models: peaks over threshold with a generalised Pareto fit (SPOT, Siffer et al. 2017).

The excesses of a score over a high empirical quantile ``u`` follow, for almost any score
distribution, a generalised Pareto distribution (Pickands-Balkema-de Haan). So::

    P(X > x) = zeta * (1 + xi (x - u) / sigma) ** (-1 / xi),   x > u,   zeta = P(X > u)

extrapolates the exceedance probability beyond the largest value seen, where the maximum of a
small calibration sample cannot. The fit is scipy's maximum-likelihood ``genpareto.fit`` with the
location fixed at 0; when it fails (too few excesses, a degenerate sample, a non-finite result) the
model falls back to the empirical quantile and says so in ``fallback``.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

MIN_EXCESSES = 20
"""Fewer excesses than this over the threshold: use the empirical quantile instead."""


@dataclass(frozen=True)
class TailFit:
    """A fitted tail of one score: threshold ``u``, exceedance rate ``zeta``, GPD ``xi``, ``sigma``."""

    u: float
    zeta: float
    xi: float
    sigma: float
    n: int
    """Sample size the tail was fitted on."""
    n_excess: int
    fallback: str | None = None
    """Why the GPD was not used (the empirical quantile was), else None."""
    x_max: float = math.nan
    """The largest value of the sample."""

    def sf(self, x: np.ndarray | float) -> np.ndarray:
        """P(X > x) under the model (empirical below ``u``, where it is not used)."""
        x = np.asarray(x, dtype=np.float64)
        if self.fallback is not None:
            return np.where(x >= self.x_max, 0.0, self.zeta)
        y = np.maximum(x - self.u, 0.0) / self.sigma
        if abs(self.xi) < 1e-9:
            tail = np.exp(-y)
        else:
            base = 1.0 + self.xi * y
            with np.errstate(divide="ignore", invalid="ignore"):
                tail = np.where(base > 0, base ** (-1.0 / self.xi), 0.0)
        return self.zeta * tail

    def quantile(self, p: float) -> float:
        """The value exceeded with probability ``p`` (p < zeta: beyond the threshold)."""
        if p <= 0:
            return math.inf
        if self.fallback is not None or p >= self.zeta:
            # the empirical quantile carries no extrapolation: its best answer is the maximum
            return self.x_max if p < self.zeta else self.u
        r = p / self.zeta
        if abs(self.xi) < 1e-9:
            return self.u - self.sigma * math.log(r)
        return self.u + self.sigma / self.xi * (r ** (-self.xi) - 1.0)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def fit_tail(x: np.ndarray, q: float = 0.98, min_excess: int = MIN_EXCESSES,
             min_xi: float | None = None) -> TailFit:  # fmt: skip
    """Fit the tail of the sample ``x`` above its empirical ``q`` quantile.

    Args:
        x: (N,) finite sample (non-finite values are dropped).
        q: the threshold quantile; its excesses are fitted.
        min_excess: fewer excesses than this give the empirical fallback.
        min_xi: a lower bound on the shape. ``0`` refuses a finite end point estimated from the
            sample (a light-tailed fit is replaced by the exponential tail, whose scale is the
            mean excess): for quantities whose extremes an hour of data does not show.
    """
    x = np.asarray(x, dtype=np.float64).ravel()
    x = x[np.isfinite(x)]
    n = int(x.size)
    if n == 0:
        return TailFit(math.nan, 0.0, 0.0, 1.0, 0, 0, "no finite values", math.nan)
    u = float(np.quantile(x, q))
    exc = x[x > u] - u
    x_max = float(x.max())
    zeta = exc.size / n
    if exc.size < min_excess:
        return TailFit(u, zeta, 0.0, 1.0, n, int(exc.size),
                       f"{exc.size} excesses over the {q:g} quantile (< {min_excess})", x_max)  # fmt: skip
    if float(exc.std()) <= 1e-12 * max(1.0, abs(u)):
        return TailFit(u, zeta, 0.0, 1.0, n, int(exc.size), "the excesses are all equal", x_max)
    from scipy.stats import genpareto

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            xi, _, sigma = genpareto.fit(exc, floc=0.0)
    except Exception as exc_err:  # noqa: BLE001 - any optimiser failure falls back, and says why
        return TailFit(u, zeta, 0.0, 1.0, n, int(exc.size),
                       f"GPD fit failed ({type(exc_err).__name__})", x_max)  # fmt: skip
    if not (math.isfinite(xi) and math.isfinite(sigma) and sigma > 0):
        return TailFit(u, zeta, 0.0, 1.0, n, int(exc.size), "GPD fit gave non-finite parameters",
                       x_max)  # fmt: skip
    # a shape beyond 1 has no mean: a handful of outliers, not a tail; cap it so one wild step
    # cannot move the threshold to infinity (the cap is reported in xi)
    xi = float(min(xi, 1.0))
    if min_xi is not None and xi < min_xi:
        xi, sigma = float(min_xi), float(exc.mean()) if min_xi == 0 else sigma
    return TailFit(u, zeta, xi, float(sigma), n, int(exc.size), None, x_max)


__all__ = ["TailFit", "fit_tail"]
