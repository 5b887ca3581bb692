"""The whole monitor step in one compiled call: normalisation, network, NLL, commit, rule."""

from __future__ import annotations

import numpy as np
from numba import njit, types

from rapt.monitor.fused.kernels import F32, JIT, aligned, finite, gaussian_nll
from rapt.monitor.fused.layout import M_A, M_D, M_DYN, M_E, M_I, M_REC, M_WARM
from rapt.monitor.fused.network import network_step
from rapt.monitor.fused.rule import decide

# one compiled signature: the observation and action may be any float32 vector (contiguous or
# strided, writable or read-only: a caller's array goes in without a copy); the rest are the
# FusedStep's own buffers
_VEC_IN = types.Array(types.float32, 1, "A", readonly=True)
_C = lambda dt: types.Array(dt, 1, "C")  # noqa: E731
_STEP_SIG = (_VEC_IN, _VEC_IN, F32, F32, _C(types.int64), _C(types.float64), F32, F32, F32,
             _C(types.boolean), _C(types.int64), _C(types.float64), _C(types.boolean),
             _C(types.float64), F32, F32, _C(types.int64))  # fmt: skip


@njit([_STEP_SIG], **JIT)
def fused_step(xo, xa, wf, pf, meta, cal, h, pred_mu, pred_lv, has_pred, t, ring, latched,
               cus, sc, scores, fired):  # fmt: skip
    """One monitor step on the raw observation ``xo`` (D,) and action ``xa`` (A,).

    State (h (E,), pred_mu/pred_lv (D,), has_pred (1,), t (1,), ring (n,), latched (1,), cus
    (D+1,)) is committed only when the input and the step are finite. Returns (ok, alarm, warm,
    t, local, global, range, cusum, risk, n_fired) with t the step count before this step;
    ``scores`` (D,) holds the NLL and ``fired[:n_fired]`` the dimensions whose gate fired. ``ok``
    False: wrong length, NaN/Inf input or overflow; nothing was changed.
    """
    d, na, ni, e = meta[M_D], meta[M_A], meta[M_I], meta[M_E]
    recurrent, dyn = meta[M_REC], meta[M_DYN]
    t_before = t[0]
    if xo.shape[0] != d or (dyn and xa.shape[0] != na) or not finite(xo):
        return False, True, False, t_before, 0.0, 0.0, 0.0, 0.0, np.inf, 0
    if dyn and not finite(xa):
        return False, True, False, t_before, 0.0, 0.0, 0.0, 0.0, np.inf, 0

    # normalisation: x = [(obs - mean) / std, (act - a_mean) / a_std]
    x = sc[0:ni]
    mean, std = pf[0:d], pf[d : 2 * d]
    op = 2 * d
    for i in range(d):
        x[i] = (xo[i] - mean[i]) / std[i]
    if dyn:
        am, ast = pf[op : op + na], pf[op + na : op + 2 * na]
        op += 2 * na
        for j in range(na):
            x[d + j] = (xa[j] - am[j]) / ast[j]

    out, hn = network_step(x, h, wf, pf, op, meta, sc[aligned(ni) :])

    if dyn:  # the prediction made at the previous step describes this observation
        mu_s, lv_s = pred_mu, pred_lv
    else:
        mu_s, lv_s = out[0:d], out[d : 2 * d]
    for i in range(d):
        scores[i] = gaussian_nll(x[i], mu_s[i], lv_s[i])

    # values near the float32 limit can overflow inside the network: never commit such a state
    ok = finite(out[0:d]) and finite(scores)
    if recurrent:
        ok = ok and finite(hn)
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

    alarm, l_risk, g_risk, r_max, c_max, risk, n_fired = decide(
        scores, xo, cal, meta, valid, t_before, cus, ring, latched, fired
    )
    warm = t_before < meta[M_WARM]
    return True, alarm, warm, t_before, l_risk, g_risk, r_max, c_max, risk, n_fired
