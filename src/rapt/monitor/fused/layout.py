"""Where the fused step finds everything: the slots of its integer and rule buffers, the order of
its parameter and scratch buffers, and the alignment of each array in them.

Every buffer is one flat array, allocated once by :class:`rapt.monitor.fused.packing.FusedStep`::

    meta (int64)   D | A | I | E | L | n_blocks | recurrent | residual | dynamics | probabilistic
                   | warmup | k | n | latch | cusum                                (the M_* slots)
    rule (float64) global_base | global_den | local_base (D) | local_den (D) | range_centre (D)
                   | range_half (D) | cusum_ref (D+1) | cusum_h (D+1)
    wf (float32)   the weight matrices (out, in) row-major, in the spec's parameter order, each
                   starting on a 64-byte boundary
    pf (float32)   obs mean (D) | obs std (D) [| act mean (A) | act std (A)] | the vectors
                   (biases, norms) in the spec's parameter order | logvar_min | logvar_max
    sc (float32)   x (I) | y (E) | a (E) | c (E) | gi (3E) | gh (3E) | h' (E) | z (L) | out (2D),
                   each starting on a 64-byte boundary

The rule buffer holds :class:`rapt.calibrate.rule.RuleParams` with every scale folded in.
"""

from __future__ import annotations

ALIGN = 16  # float32 items: every matrix and scratch vector starts on a 64-byte boundary

(M_D, M_A, M_I, M_E, M_L, M_NB, M_REC, M_RES, M_DYN, M_PROB, M_WARM, M_K, M_N, M_LATCH,
 M_CUSUM) = range(15)  # fmt: skip
N_META = 15

C_GBASE, C_GDEN = range(2)
N_CAL = 2  # the scalars before the per-dimension vectors of the rule buffer


def aligned(o):
    """The first multiple of :data:`ALIGN` at or after offset ``o`` (plain arithmetic: the packer
    calls it, the kernels compile it)."""
    return (o + ALIGN - 1) // ALIGN * ALIGN
