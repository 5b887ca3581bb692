"""The numba building blocks of the fused step: array views in, ``range`` loops, no offsets.

Matrix-vector products read each weight matrix (out, in) row-major, four rows at a time with
float32 accumulators (``fastmath`` reassociation only, so LLVM vectorises the reductions; no
``nnan``/``ninf``: the finiteness checks must stay). Indices are loop variables of ``range`` loops
over array views, which LLVM can prove non-negative: numba then drops its negative-index
wraparound code and the loops vectorise. tanh (and the sigmoid through it) is a rational
approximation that vectorises; exp/log1p in the clamps and the NLL call libm.

The Gaussian head's clamp and NLL are not written here: they are :mod:`rapt.model.gaussian`'s
functions, compiled as they are, so the numpy runtime and the kernel share one definition.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types

from rapt.model import gaussian
from rapt.monitor.fused import cache, layout

cache.drop_stale()  # before the first function is compiled or loaded from the cache

FASTMATH = {"reassoc", "contract", "nsz"}  # no nnan/ninf: isfinite must keep its meaning
# error_model="numpy": x / 0 gives inf/nan as in numpy instead of a ZeroDivisionError branch,
# which would keep LLVM from vectorising every loop with a division
JIT = {"cache": True, "nogil": True, "boundscheck": False, "error_model": "numpy"}

aligned = njit(**JIT)(layout.aligned)
soft_clamp = njit(inline="always", **JIT)(gaussian.soft_clamp)
gaussian_nll = njit(inline="always", **JIT)(gaussian.gaussian_nll)


@njit(fastmath=FASTMATH, **JIT)
def linear(w, x, b, y):
    """y = w @ x + b for w (out, in) row-major: four rows per pass share the loads of x."""
    n_out, n_in = w.shape
    n4 = n_out - n_out % 4
    for r in range(0, n4, 4):
        a0 = np.float32(0.0)
        a1 = np.float32(0.0)
        a2 = np.float32(0.0)
        a3 = np.float32(0.0)
        for i in range(n_in):
            xi = x[i]
            a0 += w[r, i] * xi
            a1 += w[r + 1, i] * xi
            a2 += w[r + 2, i] * xi
            a3 += w[r + 3, i] * xi
        y[r] = a0 + b[r]
        y[r + 1] = a1 + b[r + 1]
        y[r + 2] = a2 + b[r + 2]
        y[r + 3] = a3 + b[r + 3]
    for r in range(n4, n_out):
        a = np.float32(0.0)
        for i in range(n_in):
            a += w[r, i] * x[i]
        y[r] = a + b[r]


@njit(fastmath=FASTMATH, **JIT)
def layer_norm(x, w, b, y):
    """y = LayerNorm(x) * w + b (eps 1e-5, the statistics in float64)."""
    n = x.shape[0]
    s = 0.0
    for i in range(n):
        s += x[i]
    mu = s / n
    v = 0.0
    for i in range(n):
        d = x[i] - mu
        v += d * d
    inv = 1.0 / math.sqrt(v / n + 1e-5)
    for i in range(n):
        y[i] = np.float32((x[i] - mu) * inv) * w[i] + b[i]


# tanh(x) as a rational function (Eigen's float32 fast tanh: odd degree-13 over even degree-6
# polynomial, inputs clamped to +-7.9053): vectorisable, unlike a call into libm, within 3.5e-7
# of the exact value everywhere (numpy's float32 tanh: 6e-8). NaN stays NaN, +-Inf gives +-1.
_TA = tuple(np.float32(v) for v in (4.89352455891786e-03, 6.37261928875436e-04,
                                    1.48572235717979e-05, 5.12229709037114e-08,
                                    -8.60467152213735e-11, 2.00018790482477e-13,
                                    -2.76076847742355e-16))  # fmt: skip
_TB = tuple(np.float32(v) for v in (4.89352518554385e-03, 2.26843463243900e-03,
                                    1.18534705686654e-04, 1.19825839466702e-06))  # fmt: skip
_TCLAMP = np.float32(7.90531110763549805)
_TTINY = np.float32(0.0004)


@njit(inline="always", **JIT)
def tanh(x):
    c = x
    if x > _TCLAMP:  # comparisons, not min/max: a NaN must not turn into a number
        c = _TCLAMP
    elif x < -_TCLAMP:
        c = -_TCLAMP
    x2 = c * c
    p = x2 * _TA[6] + _TA[5]
    p = x2 * p + _TA[4]
    p = x2 * p + _TA[3]
    p = x2 * p + _TA[2]
    p = x2 * p + _TA[1]
    p = x2 * p + _TA[0]
    q = x2 * _TB[3] + _TB[2]
    q = x2 * q + _TB[1]
    q = x2 * q + _TB[0]
    r = c * p / q
    if abs(x) < _TTINY:
        r = x
    return r


@njit(inline="always", **JIT)
def sigmoid(x):
    """1 / (1 + e^-x) through tanh, as the numpy runtime computes it (no overflow)."""
    half = np.float32(0.5)
    return half * (np.float32(1.0) + tanh(half * x))


@njit(**JIT)
def silu(x):
    """x <- x * sigmoid(x) in place."""
    for i in range(x.shape[0]):
        v = x[i]
        x[i] = v * sigmoid(v)


@njit(**JIT)
def finite(x):
    for i in range(x.shape[0]):
        if not np.isfinite(x[i]):
            return False
    return True


# compiled once for float32 and float64 vectors of any layout, writable or read-only: no other
# signature is ever compiled in the control loop
F32 = types.Array(types.float32, 1, "C")
_LOAD_SIGS = [
    types.boolean(types.Array(dt, 1, "A", readonly=True), F32)
    for dt in (types.float32, types.float64)
]


@njit(_LOAD_SIGS, **JIT)
def load(src, dst):
    """dst = float32(src); False when the length differs or a value is NaN or Inf in float32 (the
    checked path flags it)."""
    if src.shape[0] != dst.shape[0]:
        return False
    ok = True
    for i in range(dst.shape[0]):
        v = np.float32(src[i])
        dst[i] = v
        ok &= np.isfinite(v)
    return ok
