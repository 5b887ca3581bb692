"""Every benchmark detector behind one adapter: fit on nominal data, score once, gate per variant.

Each detector, RAPT included, keeps the :class:`rapt.baselines.base.Detector` contract
(``fit``/``score``/``stream``); the adapter adds the decision rule it is evaluated with. A
detector's raw output on an episode set is computed once; the ``model_only`` and ``hybrid``
variants differ only in the gate fitted on the nominal calibration set (the hybrid adds the range
gate on raw observations), so both variants see exactly the same model. Two rules:

* RAPT (``rapt_fd``, ``rapt_recon``): its own per-dimension gates, fitted on the detector's
  per-dimension traces; latency is the deployed monitor's;
* the baselines: the shared :class:`~rapt.baselines.gate.ScoreGate` on the scalar score; latency
  is the detector's stream's.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from rapt.bench.config import RAPT_DETECTORS, BenchConfig
from rapt.data import Episodes


class RaptGates:
    """RAPT's own gates (:func:`rapt.calibrate.gates.fit_calibration`) over its traces."""

    @staticmethod
    def raw(det, episodes: Episodes) -> list:
        return det.traces(episodes)

    @staticmethod
    def fit_gate(det, calib_raw: list, hybrid: bool, cfg: BenchConfig | None = None):
        from rapt.calibrate.gates import GateConfig, fit_calibration

        mode = cfg.rapt_gates if cfg is not None else "envelope"
        gates = GateConfig(mode=mode, use_range=hybrid)
        if mode == "per_hour":  # 30 % of the calibration episodes check the promised rate
            gates = GateConfig(mode=mode, use_range=hybrid, target_per_hour=cfg.target_per_hour)
            n_hold = max(1, int(round(0.3 * len(calib_raw))))
            ckpt = det.checkpoint_
            envelope = ckpt.channel_schema().envelope() if hybrid else None
            return fit_calibration(calib_raw[n_hold:], det.dim_names_, gates,
                                   holdout=calib_raw[:n_hold], envelope=envelope, dt=ckpt.dt)  # fmt: skip
        return fit_calibration(calib_raw, det.dim_names_, gates)

    @staticmethod
    def risk(gate, raw_i) -> np.ndarray:
        return gate.episode_risk(*raw_i)

    @staticmethod
    def stream(det, gate):
        """The deployed monitor (default backend) with this gate: (step(obs, action), reset)."""
        mon = det.monitor(gate)
        return mon.step, mon.reset


class ScoreGates:
    """The shared :class:`~rapt.baselines.gate.ScoreGate` on a detector's scalar score."""

    @staticmethod
    def raw(det, episodes: Episodes) -> list:
        return list(zip(det.score(episodes), episodes.obs))

    @staticmethod
    def fit_gate(det, calib_raw: list, hybrid: bool, cfg: BenchConfig | None = None):
        from rapt.baselines.gate import ScoreGate

        return ScoreGate.fit([s for s, _ in calib_raw], [o for _, o in calib_raw], hybrid=hybrid)

    @staticmethod
    def risk(gate, raw_i) -> np.ndarray:
        return gate.episode_risk(*raw_i)

    @staticmethod
    def stream(det, gate):
        stream = det.stream()
        return stream.step, stream.reset


def make_detector(name: str, cfg: BenchConfig):
    """The benchmark's detector ``name`` with the run's budget (not fitted)."""
    if name in RAPT_DETECTORS:
        from rapt.baselines.rapt_detector import RaptDetector, RaptDetectorConfig

        objective = "forward_dynamics" if name == "rapt_fd" else "reconstruction"
        return RaptDetector(RaptDetectorConfig(objective=objective, preset=cfg.preset,
                                               max_updates=cfg.max_updates))  # fmt: skip
    from rapt.baselines import make_detector as make_baseline

    return make_baseline(name, quick=cfg.quick_baselines)


class BenchAdapter:
    """One benchmark detector with its gate rule (see the module docstring)."""

    def __init__(self, name: str, cfg: BenchConfig):
        self.name, self.cfg = name, cfg
        self.det = make_detector(name, cfg)
        self.gates = RaptGates if name in RAPT_DETECTORS else ScoreGates

    def fit(self, train: Episodes, val: Episodes, seed: int) -> BenchAdapter:
        self.det.fit(train, val, seed=seed)
        return self

    def raw(self, episodes: Episodes) -> list:
        """The detector's output on ``episodes``, once per set: what the gates are fitted on."""
        return self.gates.raw(self.det, episodes)

    def fit_gate(self, calib_raw: list, hybrid: bool):
        return self.gates.fit_gate(self.det, calib_raw, hybrid, self.cfg)

    def risk(self, gate, raw_i) -> np.ndarray:
        return self.gates.risk(gate, raw_i)

    def latency(self, gate, episode, steps: int) -> dict[str, float]:
        """Per-step latency of the deployed detector with this gate."""
        step, reset = self.gates.stream(self.det, gate)
        act = episode.actions
        return _time_stream(lambda t: step(episode.obs[t], None if act is None else act[t]),
                            len(episode.obs), steps, reset)  # fmt: skip


def make_adapter(name: str, cfg: BenchConfig) -> BenchAdapter:
    return BenchAdapter(name, cfg)


def _time_stream(step, length: int, steps: int, reset) -> dict[str, Any]:
    """Per-step latency over ``steps`` streamed steps (the episode replayed from reset as needed)."""
    reset()
    for t in range(min(50, length)):  # warm caches, JIT and the recurrent state
        step(t)
    times = np.empty(steps)
    t = 0
    for i in range(steps):
        if t >= length:
            reset()
            t = 0
        t0 = time.perf_counter()
        step(t)
        times[i] = time.perf_counter() - t0
        t += 1
    return {"median": float(np.median(times) * 1e3), "p99": float(np.percentile(times, 99) * 1e3),
            "steps": steps}  # fmt: skip
