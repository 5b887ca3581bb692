"""Per-dimension NLL scores l_{t,i} from the torch-free network, streaming or offline.

Both the streaming monitor and offline scoring call :meth:`Scorer.step`, so a streamed episode
gets the same scores as the same episode scored in a batch.

:class:`Scorer` (numpy runtime, from a checkpoint) and :class:`OnnxScorer` (onnxruntime, from an
exported model) are siblings behind one small protocol, :class:`ScoringBackend`; ``step`` returns
everything the caller needs (:class:`StepScores`), nothing is left on the scorer for it to read.

Objectives, at step t with observation o_t and action a_t:

* reconstruction: x_t = norm(o_t); the network's (mu, log_var) describe o_t itself.
* forward dynamics: the prediction made at step t-1 from (o_{t-1}, a_{t-1}) describes o_t;
  then x_t = [norm(o_t), norm(a_t)] makes the prediction for o_{t+1}. Step 0 has no prediction
  and is not scored (``valid`` False).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

from rapt.checkpoint import Checkpoint
from rapt.data.episodes import Episodes
from rapt.errors import ConfigError, DataError
from rapt.model.gaussian import gaussian_nll
from rapt.monitor.runtime import NumpyNet

if TYPE_CHECKING:
    from rapt.model.config import ModelConfig


@dataclass
class ScorerState:
    """Recurrent state of B streams."""

    h: np.ndarray  # (B, E)
    pred_mu: np.ndarray  # (B, D) forward dynamics: prediction for the next observation
    pred_lv: np.ndarray  # (B, D)
    has_pred: np.ndarray  # (B,) bool
    t: np.ndarray  # (B,) int64, steps since reset

    def reset(self, mask: np.ndarray | None = None) -> None:
        sel = slice(None) if mask is None else mask
        self.h[sel] = 0.0
        self.pred_mu[sel] = 0.0
        self.pred_lv[sel] = 0.0
        self.has_pred[sel] = False
        self.t[sel] = 0


class StepScores(NamedTuple):
    """What :meth:`ScoringBackend.step` returns for B streams."""

    scores: np.ndarray
    """(B, D) float32 per-dimension NLL."""
    valid: np.ndarray
    """(B,) bool: the step was scored (a prediction existed) and committed."""
    finite: np.ndarray
    """(B,) bool: the network step was finite; False means it overflowed and the state was kept."""


@runtime_checkable
class ScoringBackend(Protocol):
    """What a monitor needs from a scorer: the normalisation, the state and one checked step.

    :class:`Scorer` (numpy, from a checkpoint) and :class:`OnnxScorer` (onnxruntime, from an
    exported model) implement it; the monitor chooses its backend from :attr:`runtime` and
    :attr:`weights`, never from the class.
    """

    cfg: ModelConfig
    dim_names: list[str]
    action_names: list[str] | None
    mean: np.ndarray
    std: np.ndarray
    a_mean: np.ndarray | None
    a_std: np.ndarray | None
    dynamics: bool
    runtime: str
    """Name of the checked step's runtime: ``numpy`` or ``onnxruntime``."""
    weights: dict[str, np.ndarray] | None
    """The checkpoint's weights (what a compiled backend packs), None when only a graph exists."""

    @property
    def obs_dim(self) -> int: ...

    def init_state(self, batch: int) -> ScorerState: ...

    channel_mask: bool
    """The model was trained with channel masking: :meth:`step` takes ``missing`` channels."""

    def step(self, obs: np.ndarray, actions: np.ndarray | None, state: ScorerState,
             active: np.ndarray | None = None,
             missing: np.ndarray | None = None) -> StepScores: ...  # fmt: skip

    def score_episodes(self, episodes: Episodes, batch_size: int = 256) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]: ...  # noqa: E501

    def check_layout(self, episodes: Episodes) -> None: ...


class _NllScorer:
    """Normalisation, state, NLL and offline scoring around a network step (:meth:`predict`)."""

    runtime = ""
    weights: dict[str, np.ndarray] | None = None
    channel_mask = False

    def __init__(self, cfg: ModelConfig, dim_names, action_names, mean, std, a_mean, a_std) -> None:
        self.cfg = cfg
        self.dim_names, self.action_names = list(dim_names), action_names
        self.mean, self.std = np.asarray(mean, np.float32), np.asarray(std, np.float32)
        self.dynamics = cfg.objective == "forward_dynamics"
        if self.dynamics and a_mean is None:
            raise DataError("forward-dynamics monitor has no action normalisation")
        self.a_mean = None if a_mean is None else np.asarray(a_mean, np.float32)
        self.a_std = None if a_std is None else np.asarray(a_std, np.float32)

    def predict(self, obs: np.ndarray, z: np.ndarray, actions: np.ndarray | None, h: np.ndarray,
                missing: np.ndarray | None = None):  # fmt: skip
        """Network step: normalised (mu, log_var) and the next state. ``z`` is ``obs`` normalised;
        ``missing`` (B, D) bool marks channels whose value is a stand-in (``channel_mask``)."""
        raise NotImplementedError

    def _no_mask(self, missing: np.ndarray | None) -> None:
        if missing is not None and np.any(missing):
            raise ConfigError(
                "missing channels need a model trained with channel masking "
                "(ModelConfig.channel_mask, 'rapt train --channel-mask') on the numpy runtime; "
                f"this one ({self.runtime}) scores every channel it is given"
            )

    @property
    def obs_dim(self) -> int:
        return self.cfg.obs_dim

    def init_state(self, batch: int) -> ScorerState:
        d, e = self.cfg.obs_dim, self.cfg.embed_dim
        return ScorerState(
            h=np.zeros((batch, e), np.float32),
            pred_mu=np.zeros((batch, d), np.float32),
            pred_lv=np.zeros((batch, d), np.float32),
            has_pred=np.zeros(batch, bool),
            t=np.zeros(batch, np.int64),
        )

    def step(
        self,
        obs: np.ndarray,
        actions: np.ndarray | None,
        state: ScorerState,
        active: np.ndarray | None = None,
        missing: np.ndarray | None = None,
    ) -> StepScores:
        """Score one step of B streams; updates ``state`` in place where ``active``.

        obs: (B, D) physical units; actions: (B, A) or None. Streams not ``active`` (bad input)
        keep their state, and so do streams whose network step overflowed (``finite`` False).
        ``missing`` (B, D) or (D,) bool, for a ``channel_mask`` model: channels whose value is a
        stand-in at this step (a substituted sensor fed the prediction): the indicator tells the
        network, which corrects them from the other channels; they are scored as given.
        Returns :class:`StepScores`: scores (B, D) float32, valid (B,) bool, finite (B,) bool.
        """
        z = (obs - self.mean) / self.std
        mu, lv, h = self.predict(obs, z, actions, state.h, missing)
        if self.dynamics:
            valid = state.has_pred.copy()
            scores = gaussian_nll(z, state.pred_mu, state.pred_lv)
        else:
            scores = gaussian_nll(z, mu, lv)
            valid = np.ones(obs.shape[0], bool)
        # values near the float32 limit can overflow inside the network: never commit such a state
        finite = np.isfinite(h).all(axis=1) & np.isfinite(mu).all(axis=1) & np.isfinite(scores).all(axis=1)
        sel = finite if active is None else active & finite
        state.h[sel] = h[sel]
        if self.dynamics:
            state.pred_mu[sel], state.pred_lv[sel] = mu[sel], lv[sel]
            state.has_pred[sel] = True
        state.t[sel] += 1
        return StepScores(scores.astype(np.float32), valid & sel, finite)

    def score_episodes(
        self, episodes: Episodes, batch_size: int = 256
    ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Offline scores of every episode: a list of (scores (T, D), obs (T, D), valid (T,)).

        BLAS threads as :func:`rapt._threads.choose_threads` says (one for the small presets:
        on a busy 2-core machine two threads cost 20 times the CPU time, docs/reliability.md)."""
        from rapt._threads import blas_threads, choose_threads
        from rapt.model.config import parameter_count

        with blas_threads(choose_threads(None, parameter_count(self.cfg)).n):
            return self._score_episodes(episodes, batch_size)

    def _score_episodes(self, episodes: Episodes, batch_size: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        self.check_layout(episodes)
        out = []
        for start in range(0, len(episodes), batch_size):
            idx = range(start, min(start + batch_size, len(episodes)))
            lengths = [episodes.obs[i].shape[0] for i in idx]
            t_max, b = max(lengths), len(lengths)
            obs = np.zeros((b, t_max, self.obs_dim), np.float32)
            act = np.zeros((b, t_max, episodes.action_dim), np.float32) if self.dynamics else None
            for k, i in enumerate(idx):
                obs[k, : lengths[k]] = episodes.obs[i]
                if act is not None:
                    act[k, : lengths[k]] = episodes.actions[i]  # type: ignore[index]
            state = self.init_state(b)
            scores = np.zeros_like(obs)
            valid = np.zeros((b, t_max), bool)
            for t in range(t_max):
                scores[:, t], valid[:, t], _ = self.step(obs[:, t], None if act is None else act[:, t], state)
            for k, i in enumerate(idx):
                n = lengths[k]
                out.append((scores[k, :n].copy(), episodes.obs[i], valid[k, :n].copy()))
        return out

    def check_layout(self, episodes: Episodes) -> None:
        """The episodes must carry the checkpoint's dimensions, in its order."""
        names = self.dim_names
        if episodes.dim_names != names:
            missing = [n for n in names if n not in episodes.dim_names][:5]
            raise DataError(
                f"{episodes.source}: observation layout differs from the checkpoint's "
                f"({len(episodes.dim_names)} vs {len(names)} dimensions; missing {missing}); "
                "record the same dimensions in the same order"
            )
        if self.dynamics and episodes.actions is None:
            raise DataError(
                f"{episodes.source}: the forward-dynamics monitor needs actions, none recorded"
            )
        if self.dynamics and episodes.action_dim != self.cfg.action_dim:
            raise DataError(
                f"{episodes.source}: {episodes.action_dim} action dimensions, the checkpoint "
                f"expects {self.cfg.action_dim}"
            )



class Scorer(_NllScorer):
    """Normalisation + network + NLL for one checkpoint (numpy runtime)."""

    runtime = "numpy"

    def __init__(self, ckpt: Checkpoint) -> None:
        act = ckpt.act_norm
        super().__init__(ckpt.model, ckpt.dim_names, ckpt.action_names, ckpt.obs_norm.mean,
                         ckpt.obs_norm.std, None if act is None else act.mean,
                         None if act is None else act.std)  # fmt: skip
        self.ckpt = ckpt
        # a channel-mask model scores as its plain view (what the fused kernel packs, too); the
        # whole network, mask indicator included, steps only when a channel is missing
        view = ckpt.scoring_view()
        self.cfg, self.weights = view.model, view.weights
        self.net = NumpyNet(view.model, view.weights)
        self.channel_mask = ckpt.model.channel_mask
        self._masked_net = NumpyNet(ckpt.model, ckpt.weights) if self.channel_mask else None

    def predict(self, obs: np.ndarray, z: np.ndarray, actions: np.ndarray | None, h: np.ndarray,
                missing: np.ndarray | None = None):  # fmt: skip
        """Network step: normalised (mu, log_var) and the next state. ``z`` is ``obs`` normalised;
        ``missing`` (B, D) bool: channels whose value is a stand-in (the monitor's own
        prediction), told to the network by the indicator."""
        if missing is not None and not self.channel_mask:
            self._no_mask(missing)
        masked = missing is not None and bool(np.any(missing))
        if self.dynamics:
            z = np.concatenate([z, (actions - self.a_mean) / self.a_std], axis=1)
        if masked:
            m = np.broadcast_to(np.asarray(missing, bool), obs.shape).astype(np.float32)
            z = np.concatenate([z, m], axis=1)
            return self._masked_net.step(z.astype(np.float32), h)  # type: ignore[union-attr]
        return self.net.step(z.astype(np.float32), h)


class OnnxScorer(_NllScorer):
    """The same scores from an exported ONNX model run by onnxruntime (a sibling of
    :class:`Scorer`: there are no weights to fuse, the graph normalises inside)."""

    runtime = "onnxruntime"

    def __init__(self, path, threads: int = 1) -> None:
        import onnxruntime as ort

        from rapt.export.onnx_graph import read_contract
        from rapt.model.config import ModelConfig

        c = read_contract(path)
        self.contract: dict[str, Any] = c
        super().__init__(ModelConfig.from_dict(c["model"]), c["dim_names"], c["action_names"],
                         c["obs_mean"], c["obs_std"], c["act_mean"], c["act_std"])  # fmt: skip
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        self._two_log_std = 2 * np.log(self.std)

    def predict(self, obs, z, actions, h, missing=None):  # the graph normalises inside: raw obs
        self._no_mask(missing)
        feeds = {"obs": np.ascontiguousarray(obs, np.float32), "h_in": np.ascontiguousarray(h, np.float32)}
        if self.dynamics:
            feeds["action"] = np.ascontiguousarray(actions, np.float32)
        mu, lv, h_out = self.session.run(["mu", "log_var", "h_out"], feeds)
        return (mu - self.mean) / self.std, lv - self._two_log_std, h_out
