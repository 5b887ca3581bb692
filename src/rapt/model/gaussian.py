"""The Gaussian head's arithmetic, written once for every torch-free backend.

Both functions are plain arithmetic on numpy ufuncs, so one definition serves three callers:

* the numpy runtime (:class:`rapt.monitor.runtime.NumpyNet`, the scorers) calls them on float32
  arrays (Python-float constants stay weak, so the result is float32);
* the fused kernel compiles them with ``numba.njit`` and calls them on scalars
  (:mod:`rapt.monitor.fused.kernels`);
* the ONNX builder calls :func:`soft_clamp` on graph values whose ``+``, ``-`` and
  ``np.logaddexp(0, .)`` emit nodes (:mod:`rapt.export.onnx_graph`).

The torch network (:mod:`rapt.model.network`) keeps its own autograd versions of the same
formulas for training. Torch-free and numba-free: the deploy runtime imports this module.
"""

from __future__ import annotations

import math

import numpy as np

LOG_2PI = math.log(2 * math.pi)


def soft_clamp(raw, lo, hi):
    """The raw log-variance softly clamped to [lo, hi] (a gradient everywhere).

    ``hi - softplus(hi - raw)``, then ``lo + softplus(. - lo)``, with softplus(v) = log(1 + e^v)
    computed as ``np.logaddexp(0, v)`` (no overflow for large v; NaN stays NaN).
    """
    return lo + np.logaddexp(0.0, hi - np.logaddexp(0.0, hi - raw) - lo)


def gaussian_nll(z, mu, log_var):
    """Per-dimension negative log-likelihood of ``z`` under N(mu, exp(log_var)), normalised units:
    ``0.5 (log 2pi + log_var + (z - mu)^2 exp(-log_var))``, the training loss's formula."""
    diff = z - mu
    return 0.5 * (LOG_2PI + log_var + diff * diff * np.exp(-log_var))
