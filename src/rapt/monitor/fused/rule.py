"""The decision rule in the fused kernel: a transcription of :func:`rapt.calibrate.rule.decide`.

:mod:`rapt.calibrate.rule` defines the rule once; this is the same arithmetic over one stream,
reading the same :class:`~rapt.calibrate.rule.RuleParams` from the rule buffer
(:mod:`rapt.monitor.fused.layout`). ``tests/monitor/test_rule_parity.py`` checks it against the
numpy monitor, which calls :func:`~rapt.calibrate.rule.decide`, over streamed rollouts: a change
to the rule is made there and transcribed here.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from rapt.monitor.fused.kernels import JIT
from rapt.monitor.fused.layout import C_GBASE, C_GDEN, M_CUSUM, M_K, M_LATCH, M_N, N_CAL


@njit(**JIT)
def decide(scores, xo, cal, meta, valid, t_before, cus, ring, latched, fired):
    """Gate risks, CUSUM, k-of-n persistence and latching for one step of one stream.

    ``scores`` (D,) the NLL, ``xo`` (D,) the raw observation, ``valid`` whether the model gates
    count (a prediction exists and the warm-up is over). Updates the CUSUM ``cus`` (D+1,), the
    persistence ring (n,) and ``latched`` (1,) in place and writes the dimensions whose local,
    range or CUSUM gate fired to ``fired``. Returns (alarm, local, global, range, cusum, risk,
    n_fired).
    """
    d = scores.shape[0]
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
    return alarm, l_risk, g_risk, r_max, c_max, risk, n_fired
