"""The fused step's buffers and its adapter to the monitor: weights packed in reading order, the
decision rule's parameters, and views of the monitor's own state."""

from __future__ import annotations

import numpy as np

from rapt.model.config import ModelConfig
from rapt.model.spec import Architecture
from rapt.monitor.fused import layout
from rapt.monitor.fused.kernels import load
from rapt.monitor.fused.layout import aligned
from rapt.monitor.fused.step import fused_step

_FLOAT32 = np.dtype(np.float32)


def pack_weights(cfg: ModelConfig, weights: dict[str, np.ndarray]):
    """The weight matrices (out, in) in reading order, aligned, in one buffer; and the small
    parameters (biases, norms) in another, in the order
    :func:`rapt.monitor.fused.network.network_step` walks them.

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
        o = aligned(o + m.size)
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
    """Items of the scratch buffer (:mod:`rapt.monitor.fused.layout`)."""
    a, e = aligned, cfg.embed_dim
    return a(cfg.input_dim) + 4 * a(e) + 2 * a(3 * e) + a(cfg.latent_dim) + 2 * cfg.obs_dim


def pack_meta(cfg: ModelConfig, dynamics: bool, rule) -> np.ndarray:
    """The integer buffer: the network's shape and the rule's switches."""
    m = np.zeros(layout.N_META, np.int64)
    m[layout.M_D], m[layout.M_A] = cfg.obs_dim, cfg.action_dim if dynamics else 0
    m[layout.M_I], m[layout.M_E], m[layout.M_L] = cfg.input_dim, cfg.embed_dim, cfg.latent_dim
    m[layout.M_NB], m[layout.M_REC], m[layout.M_RES] = cfg.n_blocks, cfg.recurrent, cfg.residual
    m[layout.M_DYN], m[layout.M_PROB] = dynamics, cfg.probabilistic
    m[layout.M_WARM], m[layout.M_K], m[layout.M_N] = rule.warmup, rule.k, rule.n
    m[layout.M_LATCH], m[layout.M_CUSUM] = rule.latch, rule.use_cusum
    return m


def pack_rule(rule, d: int) -> np.ndarray:
    """The rule buffer: :class:`rapt.calibrate.rule.RuleParams` with every scale folded in."""
    return np.concatenate([
        [rule.global_base, rule.global_den],
        rule.local_base, rule.local_den, rule.range_centre, rule.range_half, rule.cusum_ref,
        rule.cusum_h if rule.use_cusum else np.ones(d + 1),
    ]).astype(np.float64)  # fmt: skip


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
        self.channel_mask = bool(getattr(scorer, "channel_mask", False))
        if self.channel_mask:  # the whole network: its mask indicator is an input slot we set
            cfg, weights = scorer.ckpt.model, scorer.ckpt.weights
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
        self.meta = pack_meta(cfg, scorer.dynamics, rule)
        self.cal = pack_rule(rule, d)
        self.sc = aligned_empty(scratch_size(cfg))
        self.sc[:] = 0.0
        # the kernel writes the normalised observation and action into sc[:d + na] and reads
        # the network input sc[:input_dim]: the indicator's slots keep what is put there
        self._indicator = self.sc[d + na : d + na + d] if self.channel_mask else None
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
        try:  # the common case: a float32/float64 vector, matched by one of load's signatures
            return load(x, dst)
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
            return load(x.reshape(n), dst)
        except TypeError:  # e.g. a non-native byte order
            return False

    def prediction(self) -> tuple[np.ndarray, np.ndarray, bool]:
        """The prediction buffers for the next observation: (pred_mu (D,), pred_lv (D,), both
        normalised views that the next step overwrites; whether they hold a prediction yet)."""
        return self.state_arrays[1], self.state_arrays[2], bool(self.state_arrays[3][0])

    def step(self, obs, action, missing=None):
        """One step on good input: :func:`fused_step`'s tuple, with ``scores`` and
        ``fired[:n_fired]`` updated; None: the checked path must take it (nothing was changed).

        A float32 vector goes into the kernel as it is; anything else is converted first.
        ``missing`` (D,) bool, for a channel-mask model: the indicator of this step.
        """
        if missing is not None:
            ind = self._indicator
            m = np.asarray(missing)
            if ind is None or m.shape != ind.shape or m.dtype.kind not in "bui":
                return None
            ind[:] = m != 0
            try:
                return self.step(obs, action)
            finally:
                ind[:] = 0.0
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
