"""The staleness guard's step for one robot in one compiled call (the fused backend's guard).

A transcription of :meth:`rapt.monitor.staleness.StalenessGuard._advance` for a single stream
with a finite reading: the run counters, the recent history and the flags, in place on the
guard's own buffers. The numpy method stays the reference; ``tests/reliability/
test_staleness.py`` checks the two flag the same steps.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from rapt.monitor.fused.kernels import JIT


@njit(**JIT)
def guard_step(x, prev, run, hist, n_hist, has_prev, limit, noisy, steady, exempt, quantum, atol,
               moving_quanta, frozen):  # fmt: skip
    """One reading ``x`` (D,) float64; fills ``frozen`` (D,) and returns how many are flagged."""
    d, window = x.shape[0], hist.shape[0]
    has = has_prev[0]
    for j in range(d):
        if has and abs(x[j] - prev[j]) <= atol:
            run[j] += 1
        else:
            run[j] = 0
        prev[j] = x[j]
    has_prev[0] = True
    k = n_hist[0]
    if k == 0:  # a new episode: its history is its first value
        for w in range(window):
            for j in range(d):
                hist[w, j] = x[j]
    slot = k % window
    for j in range(d):
        hist[slot, j] = x[j]
    n_hist[0] = k + 1
    cand = False
    for j in range(d):
        over = run[j] > limit[j]
        frozen[j] = over and noisy[j]
        if over and steady[j]:
            cand = True
    if cand:
        n_steady, moving, noisy_live, all_froze = 0, 0, False, True
        for j in range(d):
            if steady[j]:
                n_steady += 1
                lo, hi = hist[0, j], hist[0, j]
                for w in range(1, window):
                    lo, hi = min(lo, hist[w, j]), max(hi, hist[w, j])
                if hi - lo > moving_quanta * quantum[j]:
                    moving += 1
            if noisy[j] and not exempt[j]:
                noisy_live = True
            if not exempt[j] and not run[j] > limit[j]:
                all_froze = False
        others = n_steady - 1
        if (others > 0 and moving > 0.5 * others) or (not noisy_live and all_froze):
            for j in range(d):
                if steady[j] and run[j] > limit[j]:
                    frozen[j] = True
    n = 0
    for j in range(d):
        if frozen[j]:
            n += 1
    return n


def warm_up() -> None:
    """Compile (or load from the cache) before the first real step."""
    z = np.zeros(2)
    guard_step(z, z.copy(), np.zeros(2, np.int64), np.zeros((3, 2)), np.zeros(1, np.int64),
               np.zeros(1, bool), np.zeros(2, np.int64), np.ones(2, bool), np.zeros(2, bool),
               np.zeros(2, bool), np.zeros(2), 0.0, 3.0, np.zeros(2, bool))  # fmt: skip
