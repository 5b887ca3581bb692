"""Fused single-step kernel for one robot (numba): the whole monitor step in one compiled call.

:class:`rapt.monitor.runtime.NumpyNet` + :class:`rapt.monitor.scorer.Scorer` + the gates of
:class:`rapt.monitor.monitor.BatchMonitor` take about 70 small numpy operations per step, and at
batch 1 their per-call overhead costs more than streaming the weights. :class:`FusedStep` runs, in
one ``@njit`` call with every buffer allocated once: input normalisation, the network step (input
layer, residual blocks, GRU cell or bridge, latent bottleneck, decoder, output LayerNorm, head,
soft log-variance clamps), the per-dimension Gaussian NLL, the finiteness check, the state commit,
the gate risks, k-of-n persistence and latching.

Matrix-vector products read each weight matrix (out, in) row-major, four rows at a time with
float32 accumulators (``fastmath`` reassociation only, so LLVM vectorises the reductions; no
``nnan``/``ninf``: the finiteness checks must stay). All weights lie in one 64-byte aligned buffer
in the order the step reads them, so the hardware prefetcher streams them. Indices are loop
variables of ``range`` loops over array views, which LLVM can prove non-negative: numba then drops
its negative-index wraparound code and the loops vectorise. tanh (and the sigmoid through it) is a
rational approximation that vectorises; exp/log1p in the clamps and the NLL call libm. On the paper
preset the step is bound by reading the 6.5 MB of float32 weights from the L3 cache once per step
(``benchmarks/bench_core.py`` prints that bound next to the floors).

The numpy path stays the reference: only good input is handled here. Anything else (not numeric,
wrong shape, NaN/Inf, a step that overflows the network) returns ``None`` without touching the
state, and the caller runs the checked numpy step, which flags it exactly as before.

Needs numba (``pip install 'rapt-monitor[fast]'``); :mod:`rapt.monitor` imports this module only
when the fused backend is used. Compiled code is cached on disk (``cache=True``), so only the
first process on a machine pays for compilation.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types

from rapt.model.config import ModelConfig
from rapt.model.spec import Architecture

_FM = {"reassoc", "contract", "nsz"}  # no nnan/ninf: isfinite must keep its meaning
# error_model="numpy": x / 0 gives inf/nan as in numpy instead of a ZeroDivisionError branch,
# which would keep LLVM from vectorising every loop with a division
_JIT = {"cache": True, "nogil": True, "boundscheck": False, "error_model": "numpy"}
_ALIGN = 16  # floats: every matrix starts on a 64-byte boundary
_LOG_2PI = np.float32(math.log(2 * math.pi))
_FLOAT32 = np.dtype(np.float32)

# meta (int64) layout
(M_D, M_A, M_I, M_E, M_L, M_NB, M_REC, M_RES, M_DYN, M_PROB, M_WARM, M_K, M_N, M_LATCH,
 M_RANGE, M_LOCAL, M_CUSUM) = range(17)  # fmt: skip
N_META = 17
# cal (float64): the rule's parameters (rapt.calibrate.rule.RuleParams, every scale folded in):
# scalars, then base (D), den (D), centre (D), half (D), cusum_ref (D+1), cusum_h (D+1)
C_GBASE, C_GDEN, C_UNUSED = range(3)
N_CAL = 3


# ---------------------------------------------------------------------------------------------
# building blocks (separately compiled: array views in, range loops, no offset arithmetic)


@njit(fastmath=_FM, **_JIT)
def _linear(w, x, b, y):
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


@njit(fastmath=_FM, **_JIT)
def _matvec(w, x, y):
    """y = w @ x, the same loops as :func:`_linear` without the bias (the weight-streaming floor)."""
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
        y[r] = a0
        y[r + 1] = a1
        y[r + 2] = a2
        y[r + 3] = a3
    for r in range(n4, n_out):
        a = np.float32(0.0)
        for i in range(n_in):
            a += w[r, i] * x[i]
        y[r] = a


@njit(fastmath=_FM, **_JIT)
def _layer_norm(x, w, b, y):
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


@njit(inline="always", **_JIT)
def _tanh(x):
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


@njit(**_JIT)
def _silu(x):
    half = np.float32(0.5)
    one = np.float32(1.0)
    for i in range(x.shape[0]):
        v = x[i]
        x[i] = v * (half * (one + _tanh(half * v)))


@njit(**_JIT)
def _softplus(v):
    """log(1 + e^v) as numpy's logaddexp(0, v) computes it (float32)."""
    if v > 0:
        return v + np.log1p(np.exp(-v))
    if v < 0:
        return np.log1p(np.exp(v))
    if v == 0:
        return v + np.float32(math.log(2.0))
    return v + v  # NaN


@njit(**_JIT)
def _blocks(wf, pf, ow, op, n_blocks, residual, y, a, c):
    """Residual MLP blocks y <- y + fc2(silu(fc1(LN(y)))) in place; returns the next offsets."""
    e = y.shape[0]
    for _ in range(n_blocks):
        nw = pf[op : op + e]
        nb = pf[op + e : op + 2 * e]
        b1 = pf[op + 2 * e : op + 3 * e]
        b2 = pf[op + 3 * e : op + 4 * e]
        op += 4 * e
        w1 = wf[ow : ow + e * e].reshape((e, e))
        ow = _aligned(ow + e * e)
        w2 = wf[ow : ow + e * e].reshape((e, e))
        ow = _aligned(ow + e * e)
        _layer_norm(y, nw, nb, a)
        _linear(w1, a, b1, c)
        _silu(c)
        _linear(w2, c, b2, a)
        if residual:
            for i in range(e):
                y[i] = y[i] + a[i]
        else:
            for i in range(e):
                y[i] = a[i]
    return ow, op


@njit(**_JIT)
def _aligned(o):
    return (o + _ALIGN - 1) // _ALIGN * _ALIGN


@njit(**_JIT)
def _finite(x):
    for i in range(x.shape[0]):
        if not np.isfinite(x[i]):
            return False
    return True


# compiled once for float32 and float64 vectors of any layout, writable or read-only: no other
# signature is ever compiled in the control loop
_F32 = types.Array(types.float32, 1, "C")
_LOAD_SIGS = [
    types.boolean(types.Array(dt, 1, "A", readonly=True), _F32)
    for dt in (types.float32, types.float64)
]


@njit(_LOAD_SIGS, **_JIT)
def _load(src, dst):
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


# ---------------------------------------------------------------------------------------------
# the step


# one compiled signature: the observation and action may be any float32 vector (contiguous or
# strided, writable or read-only: a caller's array goes in without a copy); the rest are the
# FusedStep's own buffers
_VEC_IN = types.Array(types.float32, 1, "A", readonly=True)
_C = lambda dt: types.Array(dt, 1, "C")  # noqa: E731
_STEP_SIG = (_VEC_IN, _VEC_IN, _F32, _F32, _C(types.int64), _C(types.float64), _F32, _F32, _F32,
             _C(types.boolean), _C(types.int64), _C(types.float64), _C(types.boolean),
             _C(types.float64), _F32, _F32, _C(types.int64))  # fmt: skip


@njit([_STEP_SIG], **_JIT)
def fused_step(xo, xa, wf, pf, meta, cal, h, pred_mu, pred_lv, has_pred, t, ring, latched,
               cus, sc, scores, fired):  # fmt: skip
    """One monitor step on the raw observation ``xo`` (D,) and action ``xa`` (A,).

    State (h (E,), pred_mu/pred_lv (D,), has_pred (1,), t (1,), ring (n,), latched (1,)) is
    committed only when the input and the step are finite. Returns (ok, alarm, warm, t, local,
    global, range, risk, n_fired) with t the step count before this step; ``scores`` (D,) holds
    the NLL and ``fired[:n_fired]`` the dimensions whose local or range gate fired. ``ok`` False:
    wrong length, NaN/Inf input or overflow; nothing was changed.
    """
    d, na, ni, e, lat = meta[M_D], meta[M_A], meta[M_I], meta[M_E], meta[M_L]
    n_blocks, recurrent, residual, dyn = meta[M_NB], meta[M_REC], meta[M_RES], meta[M_DYN]
    t_before = t[0]
    if xo.shape[0] != d or (dyn and xa.shape[0] != na) or not _finite(xo):
        return False, True, False, t_before, 0.0, 0.0, 0.0, 0.0, np.inf, 0
    if dyn and not _finite(xa):
        return False, True, False, t_before, 0.0, 0.0, 0.0, 0.0, np.inf, 0
    # scratch views
    x = sc[0:ni]
    o = _aligned(ni)
    y = sc[o : o + e]
    o = _aligned(o + e)
    a = sc[o : o + e]
    o = _aligned(o + e)
    c = sc[o : o + e]
    o = _aligned(o + e)
    gi = sc[o : o + 3 * e]
    o = _aligned(o + 3 * e)
    gh = sc[o : o + 3 * e]
    o = _aligned(o + 3 * e)
    hn = sc[o : o + e]
    o = _aligned(o + e)
    zl = sc[o : o + lat]
    o = _aligned(o + lat)
    out = sc[o : o + 2 * d]

    # normalisation: x = [(obs - mean) / std, (act - a_mean) / a_std]
    op = 0
    mean, std = pf[0:d], pf[d : 2 * d]
    op = 2 * d
    for i in range(d):
        x[i] = (xo[i] - mean[i]) / std[i]
    if dyn:
        am, ast = pf[op : op + na], pf[op + na : op + 2 * na]
        op += 2 * na
        for j in range(na):
            x[d + j] = (xa[j] - am[j]) / ast[j]

    # input layer and encoder
    ow = 0
    _linear(wf[ow : ow + e * ni].reshape((e, ni)), x, pf[op : op + e], y)
    ow = _aligned(ow + e * ni)
    op += e
    ow, op = _blocks(wf, pf, ow, op, n_blocks, residual, y, a, c)

    # temporal bridge: GRU cell (r, z, n) or a per-step layer
    half = np.float32(0.5)
    one = np.float32(1.0)
    if recurrent:
        w_ih = wf[ow : ow + 3 * e * e].reshape((3 * e, e))
        ow = _aligned(ow + 3 * e * e)
        w_hh = wf[ow : ow + 3 * e * e].reshape((3 * e, e))
        ow = _aligned(ow + 3 * e * e)
        _linear(w_ih, y, pf[op : op + 3 * e], gi)
        _linear(w_hh, h, pf[op + 3 * e : op + 6 * e], gh)
        op += 6 * e
        for i in range(e):
            r = half * (one + _tanh(half * (gi[i] + gh[i])))
            z = half * (one + _tanh(half * (gi[e + i] + gh[e + i])))
            n = _tanh(gi[2 * e + i] + r * gh[2 * e + i])
            hn[i] = (one - z) * n + z * h[i]
            y[i] = hn[i]
    else:
        _linear(wf[ow : ow + e * e].reshape((e, e)), y, pf[op : op + e], a)
        ow = _aligned(ow + e * e)
        op += e
        for i in range(e):
            y[i] = _tanh(a[i])

    # latent bottleneck, decoder, output norm and head
    _linear(wf[ow : ow + lat * e].reshape((lat, e)), y, pf[op : op + lat], zl)
    ow = _aligned(ow + lat * e)
    op += lat
    _silu(zl)
    _linear(wf[ow : ow + e * lat].reshape((e, lat)), zl, pf[op : op + e], y)
    ow = _aligned(ow + e * lat)
    op += e
    ow, op = _blocks(wf, pf, ow, op, n_blocks, residual, y, a, c)
    _layer_norm(y, pf[op : op + e], pf[op + e : op + 2 * e], a)
    op += 2 * e
    _linear(wf[ow : ow + 2 * d * e].reshape((2 * d, e)), a, pf[op : op + 2 * d], out)

    # soft log-variance clamps (in place on the second half of out), then the NLL
    lo, hi = np.float32(pf[op + 2 * d]), np.float32(pf[op + 2 * d + 1])
    if meta[M_PROB]:
        for i in range(d):
            v = hi - _softplus(hi - out[d + i])
            out[d + i] = lo + _softplus(v - lo)
    else:  # the variance is not predicted: log_var = 0
        for i in range(d):
            out[d + i] = 0.0
    if dyn:  # the prediction made at the previous step describes this observation
        mu_s, lv_s = pred_mu, pred_lv
    else:
        mu_s, lv_s = out[0:d], out[d : 2 * d]
    for i in range(d):
        diff = x[i] - mu_s[i]
        scores[i] = half * (_LOG_2PI + lv_s[i] + diff * diff * np.exp(-lv_s[i]))

    # values near the float32 limit can overflow inside the network: never commit such a state
    ok = _finite(out[0:d]) and _finite(scores)
    if recurrent:
        ok = ok and _finite(hn)
    if not ok:
        return False, True, False, t_before, 0.0, 0.0, 0.0, 0.0, np.inf, 0

    # commit
    valid = (has_pred[0] or not dyn) and t_before >= meta[M_WARM]
    if recurrent:
        for i in range(e):
            h[i] = hn[i]
    if dyn:
        for i in range(d):
            pred_mu[i] = out[i]
            pred_lv[i] = out[d + i]
        has_pred[0] = True
    t[0] = t_before + 1

    # the decision rule, transcribed from rapt.calibrate.rule.decide (checked by the parity suite)
    g_base, g_den = cal[C_GBASE], cal[C_GDEN]
    base = cal[N_CAL : N_CAL + d]
    den = cal[N_CAL + d : N_CAL + 2 * d]
    centre = cal[N_CAL + 2 * d : N_CAL + 3 * d]
    halfw = cal[N_CAL + 3 * d : N_CAL + 4 * d]
    cref = cal[N_CAL + 4 * d : N_CAL + 5 * d + 1]
    c_h = cal[N_CAL + 5 * d + 1 : N_CAL + 6 * d + 2]
    use_cusum = meta[M_CUSUM]
    l_max = -np.inf
    r_max = -np.inf
    c_max = 0.0
    s = 0.0
    for i in range(d):
        s += np.float64(scores[i])
    glob = (s / d - g_base) / g_den
    if use_cusum and valid:
        cg = cus[d] + min(glob, 1.0) - cref[d]
        cus[d] = cg if cg > 0.0 else 0.0
    if use_cusum:
        c_max = cus[d] / c_h[d]
    n_fired = 0
    for i in range(d):
        loc = (np.float64(scores[i]) - base[i]) / den[i]
        l_max = max(l_max, loc)
        rg = abs(np.float64(xo[i]) - centre[i]) / halfw[i]
        r_max = max(r_max, rg)
        cr = 0.0
        if use_cusum:
            if valid:
                ci = cus[i] + min(loc, 1.0) - cref[i]
                cus[i] = ci if ci > 0.0 else 0.0
            cr = cus[i] / c_h[i]
            c_max = max(c_max, cr)
        if rg > 1.0 or cr > 1.0 or (valid and loc > 1.0):
            fired[n_fired] = i
            n_fired += 1
    l_risk = l_max if valid else 0.0
    g_risk = glob if valid else 0.0
    risk = max(max(l_risk, g_risk), r_max)
    if use_cusum:
        risk = max(risk, c_max)
    n_win = meta[M_N]
    if n_win > 1:  # k-of-n persistence: the k-th largest risk of the last n steps
        ring[t_before % n_win] = risk
        k = meta[M_K]
        srt = np.sort(ring)
        risk = srt[n_win - k]
    if np.isnan(risk):
        risk = np.inf
    alarm = risk > 1.0 or latched[0]
    if meta[M_LATCH] and alarm:
        latched[0] = True
    warm = t_before < meta[M_WARM]
    return True, alarm, warm, t_before, l_risk, g_risk, r_max, c_max, risk, n_fired


# ---------------------------------------------------------------------------------------------
# packing


def pack_weights(cfg: ModelConfig, weights: dict[str, np.ndarray]):
    """The weight matrices (out, in) in reading order, aligned, in one buffer; and the small
    parameters (biases, norms) in another, in the order :func:`fused_step` walks them.

    Both orders are the architecture spec's parameter table (:mod:`rapt.model.spec`): per layer,
    its matrices go to the first buffer and its vectors to the second, then the log-variance
    clamps. Returns (wf, small parameters, views of the matrices in wf); the caller prepends the
    normalisation constants to the small parameters.
    """
    arch = Architecture(cfg)
    mats: list[np.ndarray] = []
    small: list[np.ndarray] = []
    for p in arch.params:
        (mats if len(p.shape) == 2 else small).append(np.asarray(weights[p.key], dtype=np.float32))
    g = arch.gaussian
    small.append(np.array([g.logvar_min, g.logvar_max], np.float32))
    offsets, o = [], 0
    for m in mats:
        offsets.append(o)
        o = -(-(o + m.size) // _ALIGN) * _ALIGN
    wf = aligned_empty(o)
    wf[:] = 0.0
    views = []
    for off, m in zip(offsets, mats):
        wf[off : off + m.size] = m.ravel()
        views.append(wf[off : off + m.size].reshape(m.shape))
    return wf, np.concatenate(small), views


def aligned_empty(n: int, dtype=np.float32) -> np.ndarray:
    """An uninitialised 1-D array of n items starting on a 64-byte boundary."""
    itemsize = np.dtype(dtype).itemsize
    raw = np.empty(n * itemsize + 64, np.uint8)
    start = (-raw.ctypes.data) % 64
    return raw[start : start + n * itemsize].view(dtype)


def scratch_size(cfg: ModelConfig) -> int:
    a = lambda n: -(-n // _ALIGN) * _ALIGN  # noqa: E731
    e = cfg.embed_dim
    return a(cfg.input_dim) + 4 * a(e) + 2 * a(3 * e) + a(cfg.latent_dim) + 2 * cfg.obs_dim


class FusedStep:
    """The fused step of one monitor: packed weights, the decision rule and views of its state.

    ``state`` (a :class:`rapt.monitor.scorer.ScorerState` of one stream) and ``rule_state`` (the
    :class:`rapt.calibrate.rule.RuleState` of one stream) are the
    :class:`~rapt.monitor.monitor.BatchMonitor`'s own public state, updated in place, so
    ``reset()``, ``clear()`` and the checked numpy step see the same state.
    """

    def __init__(self, scorer, rule, state, rule_state) -> None:
        cfg = scorer.cfg
        weights = scorer.weights  # the ScoringBackend protocol: None for an ONNX session
        if weights is None:
            raise TypeError("the fused kernel needs a checkpoint's weights (not an ONNX session)")
        self.cfg = cfg
        self.dynamics = scorer.dynamics
        d, na = cfg.obs_dim, (cfg.action_dim if scorer.dynamics else 0)
        self.d, self.na = d, na
        wf, small, self.matrices = pack_weights(cfg, weights)
        norm = [scorer.mean, scorer.std]
        if scorer.dynamics:
            norm += [scorer.a_mean, scorer.a_std]
        self.wf = wf
        self.pf = np.ascontiguousarray(np.concatenate([*(np.asarray(v, np.float32) for v in norm),
                                                       small]), np.float32)  # fmt: skip
        meta = np.zeros(N_META, np.int64)
        meta[[M_D, M_A, M_I, M_E, M_L]] = d, na, cfg.input_dim, cfg.embed_dim, cfg.latent_dim
        meta[[M_NB, M_REC, M_RES]] = cfg.n_blocks, cfg.recurrent, cfg.residual
        meta[[M_DYN, M_PROB]] = scorer.dynamics, cfg.probabilistic
        meta[[M_WARM, M_K, M_N]] = rule.warmup, rule.k, rule.n
        meta[[M_LATCH, M_RANGE, M_LOCAL, M_CUSUM]] = rule.latch, 1, 1, rule.use_cusum
        self.meta = meta
        self.cal = np.concatenate([
            [rule.global_base, rule.global_den, 0.0],
            rule.local_base, rule.local_den, rule.range_centre, rule.range_half, rule.cusum_ref,
            rule.cusum_h if rule.use_cusum else np.ones(d + 1),
        ]).astype(np.float64)  # fmt: skip
        self.sc = aligned_empty(scratch_size(cfg))
        self.sc[:] = 0.0
        self.xo = np.zeros(d, np.float32)
        self.xa = np.zeros(max(na, 1), np.float32)
        self.scores = np.zeros(d, np.float32)
        self.fired = np.zeros(d, np.int64)
        # one stream: row 0 of the BatchMonitor's arrays, as views (updated in place)
        rs = rule_state
        self.state_arrays = (state.h[0], state.pred_mu[0], state.pred_lv[0], state.has_pred[0:1],
                             state.t[0:1], rs.ring[0], rs.latched[0:1], rs.cusum[0])  # fmt: skip
        self._rest = self._kernel_rest(self.state_arrays)
        self._warm_up()

    def _kernel_rest(self, state_arrays) -> tuple:
        """fused_step's arguments after the observation and action."""
        return (self.wf, self.pf, self.meta, self.cal, *state_arrays, self.sc, self.scores,
                self.fired)  # fmt: skip

    def _warm_up(self) -> None:
        """Run one step on private copies of the state (the kernels were compiled, or loaded from
        the cache, at import: their signatures are explicit), so the first real step is fast."""
        private = tuple(a.copy() for a in self.state_arrays)
        self.xo[:] = self.pf[: self.d]  # the normalisation mean: a harmless input
        if self.na:
            self.xa[:] = self.pf[2 * self.d : 2 * self.d + self.na]
        fused_step(self.xo, self.xa, *self._kernel_rest(private))
        self.xo[:] = 0.0
        self.xa[:] = 0.0

    def load(self, x, dst: np.ndarray) -> bool:
        """``x`` as float32 into ``dst``; False when the checked path must take this input."""
        try:  # the common case: a float32/float64 vector, matched by one of _load's signatures
            return _load(x, dst)
        except TypeError:
            pass
        n = dst.shape[0]
        if x is None or isinstance(x, (str, bytes)):
            return False
        try:
            x = np.asarray(x)
        except Exception:  # noqa: BLE001 - anything unusual goes through the checked path
            return False
        if x.shape not in ((n,), (1, n)):
            return False
        kind = x.dtype.kind
        if kind != "f" or x.dtype.itemsize not in (4, 8):
            if kind not in "biuf":
                return False
            x = x.astype(np.float32)  # ints, bools, float16: exact or rounded, never overflowing
        try:
            return _load(x.reshape(n), dst)
        except TypeError:  # e.g. a non-native byte order
            return False

    def prediction(self) -> tuple[np.ndarray, np.ndarray, bool]:
        """The prediction buffers for the next observation: (pred_mu (D,), pred_lv (D,), both
        normalised views that the next step overwrites; whether they hold a prediction yet)."""
        return self.state_arrays[1], self.state_arrays[2], bool(self.state_arrays[3][0])

    def step(self, obs, action):
        """One step on good input: :func:`fused_step`'s tuple, with ``scores`` and
        ``fired[:n_fired]`` updated; None: the checked path must take it (nothing was changed).

        A float32 vector goes into the kernel as it is; anything else is converted first.
        """
        if type(obs) is not np.ndarray or obs.dtype is not _FLOAT32 or obs.ndim != 1:
            if not self.load(obs, self.xo):
                return None
            obs = self.xo
        if not self.na:
            action = self.xa
        elif type(action) is not np.ndarray or action.dtype is not _FLOAT32 or action.ndim != 1:
            if not self.load(action, self.xa):
                return None
            action = self.xa
        res = fused_step(obs, action, *self._rest)
        return res if res[0] else None
