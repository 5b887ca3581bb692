"""The network step of the fused kernel: the architecture spec's layers, written out in numba.

The layers and their order are :mod:`rapt.model.spec`'s (the numpy runtime walks the same list):
input layer, encoder blocks, GRU cell or per-step bridge, latent bottleneck, decoder blocks,
output LayerNorm, head, the soft log-variance clamp. The weights are read from the packed buffers
in the order :func:`rapt.monitor.fused.packing.pack_weights` laid them out
(:mod:`rapt.monitor.fused.layout`), so the hardware prefetcher streams them.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from rapt.monitor.fused.kernels import (
    JIT,
    aligned,
    layer_norm,
    linear,
    sigmoid,
    silu,
    soft_clamp,
    tanh,
)
from rapt.monitor.fused.layout import M_D, M_E, M_I, M_L, M_NB, M_PROB, M_REC, M_RES


@njit(**JIT)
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
        ow = aligned(ow + e * e)
        w2 = wf[ow : ow + e * e].reshape((e, e))
        ow = aligned(ow + e * e)
        layer_norm(y, nw, nb, a)
        linear(w1, a, b1, c)
        silu(c)
        linear(w2, c, b2, a)
        if residual:
            for i in range(e):
                y[i] = y[i] + a[i]
        else:
            for i in range(e):
                y[i] = a[i]
    return ow, op


@njit(**JIT)
def network_step(x, h, wf, pf, op, meta, sc):
    """One step of the network on the normalised input ``x`` (I,) and the state ``h`` (E,).

    ``op`` is where the network's vectors start in ``pf`` (after the normalisation constants);
    ``sc`` is the scratch after ``x``. Returns views of ``sc``: ``out`` (2D,) = [mu (D) | log_var
    (D), clamped, or 0 when the variance is not predicted] and ``h'`` (E,) (recurrent models; else
    untouched). ``h`` itself is not changed.
    """
    d, ni, e, lat = meta[M_D], meta[M_I], meta[M_E], meta[M_L]
    n_blocks, recurrent, residual = meta[M_NB], meta[M_REC], meta[M_RES]
    o = 0
    y = sc[o : o + e]
    o = aligned(o + e)
    a = sc[o : o + e]
    o = aligned(o + e)
    c = sc[o : o + e]
    o = aligned(o + e)
    gi = sc[o : o + 3 * e]
    o = aligned(o + 3 * e)
    gh = sc[o : o + 3 * e]
    o = aligned(o + 3 * e)
    hn = sc[o : o + e]
    o = aligned(o + e)
    zl = sc[o : o + lat]
    o = aligned(o + lat)
    out = sc[o : o + 2 * d]

    # input layer and encoder
    ow = 0
    linear(wf[ow : ow + e * ni].reshape((e, ni)), x, pf[op : op + e], y)
    ow = aligned(ow + e * ni)
    op += e
    ow, op = _blocks(wf, pf, ow, op, n_blocks, residual, y, a, c)

    # temporal bridge: GRU cell (r, z, n) or a per-step layer
    if recurrent:
        w_ih = wf[ow : ow + 3 * e * e].reshape((3 * e, e))
        ow = aligned(ow + 3 * e * e)
        w_hh = wf[ow : ow + 3 * e * e].reshape((3 * e, e))
        ow = aligned(ow + 3 * e * e)
        linear(w_ih, y, pf[op : op + 3 * e], gi)
        linear(w_hh, h, pf[op + 3 * e : op + 6 * e], gh)
        op += 6 * e
        one = np.float32(1.0)
        for i in range(e):
            r = sigmoid(gi[i] + gh[i])
            z = sigmoid(gi[e + i] + gh[e + i])
            n = tanh(gi[2 * e + i] + r * gh[2 * e + i])
            hn[i] = (one - z) * n + z * h[i]
            y[i] = hn[i]
    else:
        linear(wf[ow : ow + e * e].reshape((e, e)), y, pf[op : op + e], a)
        ow = aligned(ow + e * e)
        op += e
        for i in range(e):
            y[i] = tanh(a[i])

    # latent bottleneck, decoder, output norm and head
    linear(wf[ow : ow + lat * e].reshape((lat, e)), y, pf[op : op + lat], zl)
    ow = aligned(ow + lat * e)
    op += lat
    silu(zl)
    linear(wf[ow : ow + e * lat].reshape((e, lat)), zl, pf[op : op + e], y)
    ow = aligned(ow + e * lat)
    op += e
    ow, op = _blocks(wf, pf, ow, op, n_blocks, residual, y, a, c)
    layer_norm(y, pf[op : op + e], pf[op + e : op + 2 * e], a)
    op += 2 * e
    linear(wf[ow : ow + 2 * d * e].reshape((2 * d, e)), a, pf[op : op + 2 * d], out)

    # the Gaussian head: soft log-variance clamp in place on the second half of out
    lo, hi = pf[op + 2 * d], pf[op + 2 * d + 1]
    if meta[M_PROB]:
        for i in range(d):
            out[d + i] = soft_clamp(out[d + i], lo, hi)
    else:  # the variance is not predicted: log_var = 0
        for i in range(d):
            out[d + i] = 0.0
    return out, hn
