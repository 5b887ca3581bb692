"""Observation latency: find it from the readings, and hand the controller a reading brought
back to the present.

A stalled state-estimation thread makes every channel late at once. When it sets in, the stream
jumps back: the reading that arrives equals, channel for channel, one that arrived ``k`` steps
earlier (a stale buffer re-sending old readings). No sensor fault does that to every channel, and
no nominal stream of noisy sensors repeats a whole vector, so the replay measures the lag
exactly. Substituting channels cannot help (all of them are late and nothing fresh is left to
predict from); :class:`LatencyCompensator` instead predicts the present from the late reading:

* joint positions move on by the lag times their (late) velocity;
* the gravity direction in the body frame turns by the (late) angular rate over the lag
  (``dg/dt = -w x g``), keeping its length;
* velocities and angular rates are held (their derivatives are not measured).

This is the first-order state predictor of a delay compensator. With a forward-dynamics
monitor's model attached (:class:`ModelPredictor`) it is a Smith predictor: the model's state is
kept aligned with the late readings (each consumed with the action applied at its own time), and
rolled forward over the lag with the actions applied since, which the controller knows. Numpy
only (deploy runtime); the model costs one network step per step of lag. A lag that goes away (a thread catching up) shows as a reading that
jumps forward; it is not detected, so :meth:`LatencyCompensator.reset` ends a compensation.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from rapt.channels import ChannelSchema
from rapt.errors import ConfigError

MATCH_ROLES = ("joint_pos", "joint_vel", "gyro", "gravity")
"""Sensor roles whose readings are compared to find a replayed vector."""


@dataclass(frozen=True)
class LatencyConfig:
    """How a replay is recognised and how far a late reading may be carried forward."""

    max_lag: int = 10
    """Longest replay looked for (steps): a reading equal to one at most this many steps back."""
    match_fraction: float = 0.9
    """A replay: at least this fraction of the live sensor channels exactly equal to the earlier
    reading (a channel that has not changed at all in the window is not live)."""
    max_total_lag: int = 25
    """Replays add up (a thread that stalls twice); past this many steps the reading is too old to
    carry forward and :attr:`LatencyCompensator.too_late` is set."""

    def __post_init__(self) -> None:
        if self.max_lag < 1 or self.max_total_lag < self.max_lag:
            raise ConfigError(f"LatencyConfig(max_lag={self.max_lag}, max_total_lag="
                              f"{self.max_total_lag}): need 1 <= max_lag <= max_total_lag")  # fmt: skip
        if not 0.5 <= self.match_fraction <= 1.0:
            raise ConfigError(f"LatencyConfig.match_fraction={self.match_fraction}; must be in "
                              "[0.5, 1], e.g. 0.9")  # fmt: skip


class LatencyCompensator:
    """Per step: :meth:`update` takes the raw reading and returns it brought forward by the lag
    found so far (the reading itself while no lag is known).

    Args:
        schema: the channel schema; joint positions are paired with the velocities of the same
            joint, the gravity direction with the gyro.
        dt: control period (s).
    """

    def __init__(self, schema: ChannelSchema, dt: float, config: LatencyConfig | None = None,
                 predictor: ModelPredictor | None = None) -> None:  # fmt: skip
        self.cfg = config or LatencyConfig()
        self.predictor = predictor
        if not (math.isfinite(dt) and dt > 0):
            raise ConfigError(f"dt={dt!r}; give the control period in seconds, e.g. 0.02")
        self.dt = float(dt)
        self.schema = schema
        self._match = np.concatenate([schema.indices(r) for r in MATCH_ROLES]).astype(int)
        self._sensors = np.zeros(len(schema), bool)
        self._sensors[self._match] = True
        if self._match.size < 4:
            raise ConfigError("latency compensation needs at least 4 sensor channels with a "
                              f"declared role ({', '.join(MATCH_ROLES)}); declare them in the "
                              "channel schema (--roles or --schema)")  # fmt: skip
        pos, vel = schema.joints("joint_pos"), schema.joints("joint_vel")
        both = sorted(set(pos) & set(vel))
        self._q = np.array([pos[j] for j in both], int)
        self._dq = np.array([vel[j] for j in both], int)
        axes = ("x", "y", "z")
        g = [schema.indices("gravity", a) for a in axes]
        w = [schema.indices("gyro", a) for a in axes]
        self._g = np.array([i[0] for i in g], int) if all(len(i) for i in g) else None
        self._w = np.array([i[0] for i in w], int) if all(len(i) for i in w) else None
        self.reset()

    def reset(self) -> None:
        """Forget the history and the lag (a new episode, or the stream known to be fresh)."""
        self._hist: list[np.ndarray] = []
        self.lag = 0
        """Steps the readings are late by (0: none found)."""
        self.onset_step: int | None = None
        """The step at which the first replay was seen."""
        self.too_late = False
        self._t = 0
        self._in_replay = False
        self._repeat = 0
        if getattr(self, "predictor", None) is not None:
            self.predictor.reset()

    def _replay_lag(self, x: np.ndarray) -> int:
        """The smallest k with x equal to the reading k steps back (0: none)."""
        h = self._hist
        if len(h) < 2:
            return 0
        window = np.stack(h[-self.cfg.max_lag:])
        live = (window != window[-1]).any(axis=0)
        if live.sum() < 4:
            return 0
        for k in range(1, min(self.cfg.max_lag, len(h)) + 1):
            same = (x[live] == h[-k][live]).mean()
            if same >= self.cfg.match_fraction:
                return k
        return 0

    def update(self, obs: np.ndarray) -> np.ndarray:
        """The reading brought forward by the current lag (a copy; ``obs`` is not changed)."""
        obs = np.asarray(obs)
        self.observe(obs)
        if self.predictor is not None:
            return self.predictor.present(obs, self.lag, self._sensors)
        return self.forward(obs, self.lag)

    def observe(self, obs: np.ndarray) -> int:
        """Look for a replay in the raw reading (D,); returns the steps of lag found at this step
        (0: none; :attr:`lag` holds the total)."""
        obs = np.asarray(obs)
        if obs.shape != self._sensors.shape:
            return 0  # a reading of the wrong length: the monitor flags it, nothing to compare
        before = self.lag
        x = obs[self._match].astype(np.float64)
        k = self._replay_lag(x) if np.isfinite(x).all() else 0
        if k == 1:
            self._repeat += 1
        else:
            if self._repeat == 1:  # one repeated reading, then the stream moved on: a 1-step lag
                self._add(1, self._t - 1)
            self._repeat = 0  # (a longer run of repeats is a frozen stream, not a lag)
        if k > 1 and not self._in_replay:
            self._add(k, self._t)
        self._in_replay = k > 1
        self._hist.append(x)
        if len(self._hist) > self.cfg.max_lag + 1:
            self._hist.pop(0)
        self._t += 1
        return self.lag - before

    def record_action(self, action: np.ndarray) -> None:
        """The action applied at this step (after :meth:`update`): the model predictor rolls
        the late state forward with it."""
        if self.predictor is not None:
            self.predictor.record_action(action)

    def _add(self, k: int, step: int) -> None:
        if self.onset_step is None:
            self.onset_step = step
        self.lag += k
        if self.lag > self.cfg.max_total_lag:
            self.too_late = True

    def forward(self, obs: np.ndarray, steps: int) -> np.ndarray:
        """``obs`` carried ``steps`` control periods forward (first order)."""
        out = np.array(obs, dtype=np.float32, copy=True)
        if steps <= 0:
            return out
        h = steps * self.dt
        if self._q.size:
            out[self._q] = obs[self._q] + h * obs[self._dq]
        if self._g is not None and self._w is not None:
            g = np.asarray(obs[self._g], np.float64)
            w = np.asarray(obs[self._w], np.float64)
            angle = float(np.linalg.norm(w)) * h
            if angle > 0:
                axis = -w / np.linalg.norm(w)  # g turns opposite to the body's rotation
                g = (g * math.cos(angle) + np.cross(axis, g) * math.sin(angle)
                     + axis * float(axis @ g) * (1 - math.cos(angle)))  # fmt: skip
            out[self._g] = g
        return out


class ModelPredictor:
    """The present reading from late ones, through a forward-dynamics model (numpy runtime).

    Readings are indexed by the time they were taken (``step - lag``). The model consumes each
    with the action applied at that time and the command and last action of that time (those
    channels are never late); its state after every time is kept, so that when a replay reveals
    a lag the model is rewound to the time of the replayed reading. The present is the model
    rolled forward, on its own mean predictions, over the ``lag`` most recent actions.

    Args:
        scorer: the monitor's :class:`~rapt.monitor.scorer.Scorer` (forward dynamics); its state
            here is separate from the monitor's.
        history: steps of states and inputs kept (at least the longest lag compensated).
    """

    def __init__(self, scorer: Any, history: int = 32) -> None:
        if not getattr(scorer, "dynamics", False):
            raise ConfigError("ModelPredictor needs a forward-dynamics monitor (objective "
                              "forward_dynamics); a reconstruction model predicts nothing ahead")  # fmt: skip
        self.scorer, self.history = scorer, int(history)
        self.reset()

    def reset(self) -> None:
        self._t = 0
        self._obs: deque[np.ndarray] = deque(maxlen=self.history)  # received readings by step
        self._act: deque[np.ndarray] = deque(maxlen=self.history)  # applied actions by step
        self._state: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # time -> (h, mu) after it
        self._done = -1  # the latest time consumed
        self._pending: tuple[int, np.ndarray] | None = None  # a fresh reading awaiting its action

    def record_action(self, action: np.ndarray) -> None:
        self._act.append(np.asarray(action, np.float32).reshape(-1))
        self._t += 1
        if self._pending is not None and self._pending[0] == self._t - 1:
            self._consume(*self._pending)
            self._pending = None

    def _at(self, buf: deque, step: int) -> np.ndarray | None:
        """``buf``'s entry of ``step`` (None when it is no longer kept)."""
        i = step - (self._t - len(buf)) if buf is self._act else step - (self._t + 1 - len(buf))
        return buf[i] if 0 <= i < len(buf) else None

    def _consume(self, time: int, reading: np.ndarray) -> None:
        """Step the model on the reading taken at ``time`` (the channels that are never late
        are those received at ``time``)."""
        s = self.scorer
        prev = self._state.get(time - 1)
        h = prev[0] if prev is not None else np.zeros((1, s.cfg.embed_dim), np.float32)
        a = self._at(self._act, time)
        x = reading[None].astype(np.float32)
        z = (x - s.mean) / s.std
        mu, _, h = s.predict(x, z, a[None], h)
        self._state[time] = (h, mu[0] * s.std + s.mean)
        self._done = time
        for old in [k for k in self._state if k < self._t - self.history]:
            del self._state[old]

    def present(self, obs: np.ndarray, lag: int, sensors: np.ndarray) -> np.ndarray:
        """``obs`` (received now) with its ``sensors`` channels predicted for now."""
        obs = np.asarray(obs, np.float32)
        self._obs.append(obs.copy())
        t = self._t
        if lag <= 0:
            self._pending = (t, obs.copy())  # consumed once its action is known
            return obs.copy()
        self._pending = None  # the fresh reading before the lag set in is re-taken late
        time = t - lag
        now = self._at(self._obs, time)
        if now is None:  # the lag reaches past the history: nothing to align with
            return obs.copy()
        reading = now.copy()
        reading[sensors] = obs[sensors]
        for old in [k for k in self._state if k >= time]:
            del self._state[old]  # rewind: readings after ``time`` are re-taken late
        self._consume(time, reading)
        s = self.scorer
        h, mu = self._state[time]
        for j in range(time + 1, t):
            received = self._at(self._obs, j)
            x = received.copy()
            x[sensors] = mu[sensors]
            z = (x[None] - s.mean) / s.std
            out, _, h = s.predict(x[None].astype(np.float32), z.astype(np.float32),
                                  self._at(self._act, j)[None], h)  # fmt: skip
            mu = out[0] * s.std + s.mean
        result = obs.copy()
        result[sensors] = mu[sensors]
        return result


__all__ = ["LatencyCompensator", "LatencyConfig", "MATCH_ROLES", "ModelPredictor"]
