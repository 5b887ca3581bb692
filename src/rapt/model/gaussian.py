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

# float32 constants: numba types a Python float as float64, and float32 inputs must be computed in
# float32 by the kernel as by numpy (where a float32 scalar and a Python float act alike)
_ZERO = np.float32(0.0)
_HALF = np.float32(0.5)
_LOG_2PI = np.float32(LOG_2PI)


def soft_clamp(raw, lo, hi):
    """The raw log-variance softly clamped to [lo, hi] (a gradient everywhere).

    ``hi - softplus(hi - raw)``, then ``lo + softplus(. - lo)``, with softplus(v) = log(1 + e^v)
    computed as ``np.logaddexp(0, v)`` (no overflow for large v; NaN stays NaN).
    """
    return lo + np.logaddexp(_ZERO, hi - np.logaddexp(_ZERO, hi - raw) - lo)


def gaussian_nll(z, mu, log_var):
    """Per-dimension negative log-likelihood of ``z`` under N(mu, exp(log_var)), normalised units:
    ``0.5 (log 2pi + log_var + (z - mu)^2 exp(-log_var))``, the training loss's formula."""
    diff = z - mu
    return _HALF * (_LOG_2PI + log_var + diff * diff * np.exp(-log_var))
