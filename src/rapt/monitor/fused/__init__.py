"""Fused single-step kernel for one robot (numba): the whole monitor step in one compiled call.

:class:`rapt.monitor.runtime.NumpyNet` + :class:`rapt.monitor.scorer.Scorer` + the gates of
:class:`rapt.monitor.monitor.BatchMonitor` take about 70 small numpy operations per step, and at
batch 1 their per-call overhead costs more than streaming the weights. :func:`fused_step` runs, in
one ``@njit`` call with every buffer allocated once: input normalisation, the network step, the
per-dimension Gaussian NLL, the finiteness check, the state commit, the gate risks, k-of-n
persistence and latching. One module per job:

* :mod:`~rapt.monitor.fused.kernels`: the numba primitives (matrix-vector product, LayerNorm,
  tanh, the shared clamp and NLL of :mod:`rapt.model.gaussian`, input loading);
* :mod:`~rapt.monitor.fused.network`: the network step, layer by layer of the architecture spec;
* :mod:`~rapt.monitor.fused.rule`: the transcription of :func:`rapt.calibrate.rule.decide`;
* :mod:`~rapt.monitor.fused.step`: :func:`fused_step`, which joins them;
* :mod:`~rapt.monitor.fused.staleness`: the staleness guard's step for one robot;
* :mod:`~rapt.monitor.fused.layout` and :mod:`~rapt.monitor.fused.packing`: the buffers, the
  weight packing and :class:`FusedStep`, the adapter to the monitor's state.

All weights lie in one 64-byte aligned buffer in the order the step reads them, so the hardware
prefetcher streams them. On the paper preset the step is bound by reading the 6.5 MB of float32
weights from the L3 cache once per step (``benchmarks/bench_core.py`` prints that bound next to
the floors).

The numpy path stays the reference: only good input is handled here. Anything else (not numeric,
wrong shape, NaN/Inf, a step that overflows the network) returns ``None`` without touching the
state, and the caller runs the checked numpy step, which flags it exactly as before.

Needs numba (``pip install 'rapt-monitor[fast]'``); :mod:`rapt.monitor` imports this package only
when the fused backend is used. Compiled code is cached on disk (``cache=True``), so only the
first process on a machine pays for compilation; :mod:`~rapt.monitor.fused.cache` drops it when
any of the sources above changed (numba itself checks only the file that defines a function).
"""

from rapt.monitor.fused.packing import FusedStep, aligned_empty, pack_weights, scratch_size
from rapt.monitor.fused.step import fused_step

__all__ = ["FusedStep", "aligned_empty", "fused_step", "pack_weights", "scratch_size"]
