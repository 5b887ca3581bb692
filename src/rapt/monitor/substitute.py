"""Sensor-fault accommodation: feed the controller the monitor's own prediction for a bad channel.

A forward-dynamics monitor predicts every observation channel one step ahead. When it names
specific sensor channels (the local or range gate fires on them, or the staleness guard sees them
frozen), :class:`ChannelSubstitution` replaces those channels of the observation by the predicted
mean, clamped into the channel envelope. The caller feeds the corrected observation both to the
policy and back to the monitor, so the model runs open loop on the substituted channels and closed
loop on the rest (analytical redundancy)::

    raw o_t ──► begin(o_t, mu_t, sigma_t) ──► o'_t ──► policy ──► a_t
                  ▲ (channels in `active`: o'_t = clip(mu_t, lo, hi))  │
                  │                                                  ▼
    mu_{t+1} ◄── monitor.step(o'_t, a_t) ──► verdict ──► observe(verdict): new channels

Substitution by source: with an estimate attached (:class:`ChannelEstimate`, such as the kinematic
orientation of :mod:`rapt.monitor.orientation`), channels whose role is in
``SubstitutionConfig.estimate_roles`` (default the IMU: ``gyro`` and ``gravity``) take the
estimate's value instead of the prediction, and the estimate stops reading those channels while
they are substituted; the other channels (the joints) keep the model's prediction. Without an
estimate every channel comes from the prediction.

Per channel, a substitution lasts until its raw reading has agreed with the prediction for
``release_s`` (``|o - mu| <= release_sigma * sigma * sqrt(1 + k)``, k the steps substituted so far
up to ``drift_s``: the open-loop prediction drifts, so the band widens with it; and not frozen:
neither flagged by the staleness statistics nor, for an IMU channel, a reading equal to the one
before, which no live IMU repeats),
or until ``max_s``; a channel from an estimate is released once its reading has agreed with the
estimate within ``release_sigma`` times the estimate's standard deviation (no widening: the
estimate does not drift). A channel flagged again within ``rearm_s`` of its release is held to the
bound (no flapping between a biased reading and its prediction). At the bound, or when more than ``max_fraction`` of the sensor channels are flagged at once (a
fault that corrupts everything, such as a stale state estimate, leaves nothing to predict from),
:attr:`ChannelSubstitution.escalated` is set and the caller switches to its fallback response.

:class:`ResponsePolicy` picks the response from the cause the physical consistency checks point
to at detection: sensor evidence -> ``substitute``; actuator or contact evidence -> ``stand``;
otherwise the configured default. Numpy only (no torch); a step costs tens of microseconds.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from rapt.channels import ChannelSchema
from rapt.errors import ConfigError
from rapt.monitor.staleness import StalenessGuard

SENSOR_ROLES = ("gyro", "gravity", "orientation", "linear_acc", "joint_pos", "joint_vel",
                "joint_torque")  # fmt: skip
"""Roles whose channels are sensor readings and may be substituted (never commands or actions)."""
VECTOR_ROLES = ("gyro", "gravity", "orientation", "linear_acc")
"""Roles measured as one vector by one device: a fault on one axis is taken to hit all axes."""
CAUSES = ("sensor", "latency", "actuator", "contact", "unknown")
SOURCES = ("prediction", "estimate")
"""Where a substituted channel's value comes from: the monitor's prediction or an attached estimate."""
RESPONSES = ("substitute", "stand", "hold", "stop")


@dataclass(frozen=True)
class SubstitutionConfig:
    """When channels are substituted, for how long, and when to give up."""

    roles: tuple[str, ...] = SENSOR_ROLES
    """Channel roles that may be substituted; flagged channels of other roles are ignored."""
    release_s: float = 1.0
    """A channel is released once its raw reading has agreed with the prediction this long."""
    release_sigma: float = 3.0
    """Agreement: ``|raw - predicted mean| <= release_sigma * predicted std``."""
    drift_s: float = 1.0
    """The release band widens as ``sqrt(1 + k)`` over the first ``drift_s`` of a substitution."""
    resync_s: float = 0.5
    """After a release the model gates may not name the channel again for this long (the model,
    fed its own prediction so far, needs a few real readings to catch up)."""
    rearm_s: float = 2.0
    """A channel flagged again this soon after its release (but after ``resync_s``) is held
    until the bound."""
    max_s: float = 10.0
    """Bound on one channel's substitution (s); past it the substitution escalates."""
    max_fraction: float = 0.5
    """More than this fraction of the substitutable channels flagged at once escalates instead
    (too little is left measured to predict the rest from)."""
    expand: bool = True
    """Substitute the sibling channels of a flagged one: the other readings of the same joint, the
    other axes of a vector sensor and the other vector sensors of its group (one IMU reports the
    gyro and the gravity direction)."""
    use_staleness: bool = True
    """Flag frozen channels with the calibration's staleness statistics (on the raw readings)."""
    escalate_unsubstitutable: bool = True
    """A flagged sensor channel whose role is not in ``roles`` (say the IMU, when the model cannot
    predict it open loop) escalates at once: substituting the rest would not remove the fault."""
    estimate_roles: tuple[str, ...] = ("gyro", "gravity")
    """Roles whose substituted value comes from the attached :class:`ChannelEstimate`, when there
    is one and it provides the channel (the kinematic orientation: the IMU); the other roles, and
    every role without an estimate, come from the prediction."""
    others_with_estimate: bool = False
    """While the estimate replaces channels (the IMU), also take the other channels the model
    gates name. Off by default: a wrong IMU makes the policy move its joints unexpectedly, and
    replacing those by the open-loop prediction fells the robot (the closed-loop benchmark);
    frozen channels and readings outside the envelope are still taken."""
    reconstruct: bool = True
    """With a monitor trained with channel masking (``Monitor.channel_mask``): the channels
    substituted from the prediction enter the model as missing, so it predicts them from the
    other channels (cross-channel reconstruction) instead of rolling its own prediction open
    loop. No effect on other monitors."""
    settle_s: float = 0.2
    """Channels the model gates name are taken during this long after a substitution starts;
    later only frozen channels and readings outside the envelope are added: with some inputs
    open loop, the model's surprise on the others is no longer evidence of a sensor fault."""

    def __post_init__(self) -> None:
        bad = [r for r in self.roles if r not in SENSOR_ROLES]
        bad += [r for r in self.estimate_roles if r not in SENSOR_ROLES]
        if bad:
            raise ConfigError(f"SubstitutionConfig.roles has {bad}; substitutable roles: "
                              f"{', '.join(SENSOR_ROLES)}")  # fmt: skip
        for name in ("release_s", "release_sigma", "drift_s", "rearm_s", "max_s", "settle_s",
                     "resync_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"SubstitutionConfig.{name}={v!r} must be a finite number > 0")
        if not 0.0 < self.max_fraction <= 1.0:
            raise ConfigError(f"SubstitutionConfig.max_fraction={self.max_fraction!r} must be in (0, 1]")
        if self.release_s >= self.max_s:
            raise ConfigError(f"SubstitutionConfig.release_s={self.release_s} must be below "
                              f"max_s={self.max_s}")  # fmt: skip


def envelope(schema: ChannelSchema, range_lo, range_hi) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) (D,) float32: the declared channel envelope, the calibration's range bounds where
    a channel declares none."""
    lo, hi = schema.envelope()
    lo = np.where(np.isnan(lo), np.asarray(range_lo, np.float64), lo)
    hi = np.where(np.isnan(hi), np.asarray(range_hi, np.float64), hi)
    with np.errstate(over="ignore"):  # a channel without any range limit (+-1e300): +-inf
        return lo.astype(np.float32), hi.astype(np.float32)


class ChannelEstimate(Protocol):
    """A second source of some channels' values, computed from the other channels (analytical
    redundancy), e.g. :class:`rapt.monitor.orientation.OrientationEstimator` for the IMU."""

    def provides(self) -> tuple[np.ndarray, np.ndarray]:
        """(indices (k,), standard deviations (k,)): the channels it estimates, and the typical
        error of each on nominal operation (physical units)."""
        ...

    def reset(self) -> None: ...

    def update(self, obs: np.ndarray, trusted: bool, out: np.ndarray) -> None:
        """One step on ``obs`` (D,), whose substituted channels are already replaced; ``trusted``:
        the estimated channels' own readings may be used. Writes the estimates into ``out`` (D,)
        at its indices."""
        ...


class ChannelSubstitution:
    """Which channels are replaced by the prediction, per step of one stream.

    Use: ``sub.reset()`` per episode; per step ``o = sub.begin(raw, mu, sigma)`` before the policy,
    then ``sub.observe(verdict)`` after ``monitor.step(o, action)`` (with a channel-mask monitor,
    ``monitor.step(o, action, missing=sub.predicted)``: cross-channel reconstruction).

    Args:
        schema: the channels (roles, joints, declared envelope).
        lo, hi: (D,) the envelope predictions are clamped into (see :func:`envelope`).
        dt: control period (s).
        config: timing and scope.
        staleness: a fitted :class:`StalenessGuard` run on the raw readings (None: not used).
        estimate: a :class:`ChannelEstimate` the roles in ``config.estimate_roles`` come from
            (None: everything from the prediction).
    """

    def __init__(self, schema: ChannelSchema, lo: np.ndarray, hi: np.ndarray, dt: float,
                 config: SubstitutionConfig | None = None,
                 staleness: StalenessGuard | None = None,
                 estimate: ChannelEstimate | None = None) -> None:  # fmt: skip
        self.config = cfg = config or SubstitutionConfig()
        d = len(schema)
        self.schema, self.dim_names = schema, schema.names
        self.lo, self.hi = np.asarray(lo, np.float32), np.asarray(hi, np.float32)
        if self.lo.shape != (d,) or self.hi.shape != (d,) or not (self.lo <= self.hi).all():
            raise ConfigError(f"envelope lo/hi must be (D,) = ({d},) with lo <= hi")
        self.allowed = np.array([c.role in cfg.roles for c in schema.channels])
        self._sensor = np.array([c.role in SENSOR_ROLES for c in schema.channels])
        # a live IMU reading never repeats exactly (noise): one that does is not agreement
        self._vector = np.array([c.role in VECTOR_ROLES for c in schema.channels])
        self._prev_raw = np.full(d, np.nan, np.float32)
        self._moved = np.ones(d, bool)
        # clearly outside: 5 % of the width beyond a limit (noise at a joint stop is not evidence)
        pad = 0.05 * (self.hi - self.lo)
        self._lo_far, self._hi_far = self.lo - pad, self.hi + pad
        self.siblings = _siblings(schema, self.allowed) if cfg.expand else [[j] for j in range(d)]
        self.release_steps = max(1, int(round(cfg.release_s / dt)))
        self.max_steps = max(self.release_steps + 1, int(round(cfg.max_s / dt)))
        self.max_active = max(1, int(cfg.max_fraction * self.allowed.sum()))
        self.settle_steps = int(round(cfg.settle_s / dt))
        self.drift_steps = max(0, int(round(cfg.drift_s / dt)))
        self.rearm_steps = int(round(cfg.rearm_s / dt))
        self.resync_steps = int(round(cfg.resync_s / dt))
        self.guard = staleness if cfg.use_staleness else None
        self.active = np.zeros(d, bool)
        """(D,) channels substituted at the last :meth:`begin`."""
        self.out = np.zeros(d, np.float32)
        self._since = np.zeros(d, np.int64)
        self._agree = np.zeros(d, np.int64)
        self._pending = np.zeros(d, bool)
        self._ok = np.zeros(d, bool)
        self._tmp = np.zeros(d, np.float32)
        self._band = np.zeros(d, np.float32)
        self._released = np.zeros(d, np.int64)
        self._sticky = np.zeros(d, bool)
        self._outside = np.zeros(d, bool)
        self.estimate = estimate
        self.from_estimate = np.zeros(d, bool)
        """(D,) channels whose substituted value comes from :attr:`estimate`."""
        self._est_sd = np.zeros(d, np.float32)
        if estimate is not None:
            idx, sd = estimate.provides()
            idx = np.asarray(idx, np.int64)
            if idx.size and (idx.min() < 0 or idx.max() >= d):
                raise ConfigError(f"the estimate provides channels {idx.tolist()}, outside 0..{d - 1}")
            self.from_estimate[idx] = [schema.channels[j].role in cfg.estimate_roles for j in idx]
            self.from_estimate &= self.allowed
            self._est_sd[idx] = np.asarray(sd, np.float32)
        self._est_idx = np.flatnonzero(self.from_estimate)
        self._src = np.zeros(d, np.float32)
        self._est_in = np.zeros(d, np.float32)
        self._est_out = np.zeros(d, np.float64)
        self.reset()

    @classmethod
    def from_monitor(cls, monitor, schema: ChannelSchema | None = None,
                     config: SubstitutionConfig | None = None, dt: float = 0.02,
                     estimate: ChannelEstimate | None = None) -> ChannelSubstitution:  # fmt: skip
        """Built from a :class:`~rapt.monitor.Monitor`: its calibration's range bounds fill the
        envelope where ``schema`` (default: every channel ``other``, nothing substitutable)
        declares none; its staleness statistics find frozen channels; ``estimate``: the source
        of the ``estimate_roles`` channels (see :class:`ChannelEstimate`)."""
        names = list(monitor.dim_names)
        schema = schema or ChannelSchema.unknown(names)
        schema.check_names(names, where="monitor")
        cal = monitor.calibration
        lo, hi = envelope(schema, cal.range_lo, cal.range_hi)
        guard = None
        if cal.staleness is not None:
            guard = StalenessGuard.from_dict(cal.staleness)
        return cls(schema, lo, hi, dt, config, guard, estimate)

    def reset(self) -> None:
        """Start a new episode: nothing substituted, not escalated."""
        self.active[:] = False
        self._pending[:] = False
        self._since[:] = 0
        self._agree[:] = 0
        self._sticky[:] = False
        self._released[:] = -(10**9)
        self._prev_raw[:] = np.nan
        self.t = 0
        """Steps since the reset."""
        self._started = -1  # step the current run of substitutions began (-1: none running)
        self.escalated: str | None = None
        """Why substitution gave up (the bound, too many channels), else None; latched."""
        self.steps_substituted = 0
        """Steps with at least one channel substituted since the reset."""
        self.ever = np.zeros(len(self.dim_names), bool)
        """(D,) channels substituted at any step since the reset."""
        if self.guard is not None:
            self.guard.reset()
        if self.estimate is not None:
            self.estimate.reset()

    def flag(self, channels) -> None:
        """Substitute ``channels`` (names or indices) from the next :meth:`begin` on. A sensor
        channel whose role is not substitutable escalates (``escalate_unsubstitutable``)."""
        for c in channels:
            j = self.dim_names.index(c) if isinstance(c, str) else int(c)
            if self.allowed[j]:
                for k in self.siblings[j]:
                    self._pending[k] = True
            elif self._sensor[j] and self.escalated is None and self.config.escalate_unsubstitutable:
                self.escalated = f"{self.dim_names[j]} is faulty and not substitutable"

    def observe(self, verdict) -> None:
        """Take the channels the monitor named in ``verdict`` (its ``triggered`` names): all of
        them while no substitution has run longer than ``settle_s``, later only those outside the
        envelope."""
        if not (verdict.is_anomaly and verdict.triggered):
            return
        idx = [self.dim_names.index(n) for n in verdict.triggered]
        if self.estimate is not None and not self.config.others_with_estimate:
            held = self.active | self._pending
            if held[self.from_estimate].any() or self.from_estimate[idx].any():
                idx = [j for j in idx if self.from_estimate[j] or self._outside[j]]
        settling = self._started < 0 or self.t - self._started <= self.settle_steps
        self.flag([j for j in idx if self._outside[j]
                   or (settling and self.t - self._released[j] > self.resync_steps)])  # fmt: skip

    def begin(self, raw: np.ndarray, mean: np.ndarray | None, std: np.ndarray | None) -> np.ndarray:
        """The observation to use at this step (a buffer reused across steps).

        raw: (D,) the reading, physical units; mean, std: (D,) the monitor's prediction for it
        (``Monitor.predict_next()`` / ``prediction_std()``), None before the first prediction
        (then nothing can be substituted and ``raw`` comes back unchanged).
        """
        raw = np.asarray(raw, np.float32).reshape(-1)
        frozen = None
        if self.guard is not None:
            self.guard.step(raw)
            frozen = self.guard.frozen
            self.flag(np.flatnonzero(frozen & ~self.active))
        np.copyto(self.out, raw)
        np.not_equal(raw, self._prev_raw, out=self._moved)
        np.copyto(self._prev_raw, raw)
        np.less(raw, self._lo_far, out=self._outside)
        self._outside |= raw > self._hi_far
        if mean is None or std is None:
            if self.estimate is not None:  # keep the estimate running on the raw reading
                self.estimate.update(raw, True, self._est_out)
            return self.out
        act = self.active
        self.t += 1
        src = self._src  # this step's replacement values: the prediction, the estimate
        held = act | self._pending
        any_held = bool(held.any())
        if any_held:
            np.clip(mean, self.lo, self.hi, out=src)
        if self.estimate is not None:
            # the estimate reads the joints as substituted, and not its own channels while they
            # are substituted (or about to be)
            est_in = raw
            if any_held:
                est_in = self._est_in
                np.copyto(est_in, raw)
                np.copyto(est_in, src, where=held & ~self.from_estimate)
            trusted = not (any_held and (held & self.from_estimate).any())
            self.estimate.update(est_in, trusted, self._est_out)
            if any_held:
                j = self._est_idx
                src[j] = np.clip(self._est_out[j], self.lo[j], self.hi[j])
        if act.any():  # release channels whose reading agrees with their source again
            np.subtract(raw, src, out=self._tmp)
            np.abs(self._tmp, out=self._tmp)
            np.minimum(self._since, self.drift_steps, out=self._band, casting="unsafe")
            self._band += 1.0
            np.sqrt(self._band, out=self._band)
            self._band *= self.config.release_sigma * std
            if self.estimate is not None:  # the estimate does not drift: a fixed band
                np.copyto(self._band, self.config.release_sigma * self._est_sd, where=self.from_estimate)
            np.less_equal(self._tmp, self._band, out=self._ok)
            if frozen is not None:
                self._ok &= ~frozen
            self._ok &= self._moved | ~self._vector  # a stuck IMU reading never agrees
            self._ok &= ~self._sticky
            self._agree[:] = np.where(act & self._ok, self._agree + 1, 0)
            self._since[act] += 1
            done = act & (self._agree >= self.release_steps) & ~self._pending
            if done.any():
                act &= ~done
                self._released[done] = self.t
            if self.escalated is None and (self._since[act] > self.max_steps).any():
                self.escalated = f"substitution longer than {self.config.max_s:g} s"
        new = self._pending & ~act
        if new.any():
            act |= new
            self._sticky |= new & (self.t - self._released <= self.rearm_steps)
            self._since[new] = 0
            self._agree[new] = 0
        self._pending[:] = False
        if act.sum() > self.max_active:
            if self.escalated is None:
                self.escalated = (f"{int(act.sum())} channels flagged, more than "
                                  f"{self.max_active} can be predicted from the rest")  # fmt: skip
            act[:] = False  # open loop on most inputs: the prediction would only drift
            return self.out
        if not act.any():
            self._started = -1
        elif self._started < 0:
            self._started = self.t
        if act.any():
            np.copyto(self.out, src, where=act)
            self.steps_substituted += 1
            self.ever |= act
        return self.out

    @property
    def predicted(self) -> np.ndarray:
        """(D,) bool: channels substituted at the last :meth:`begin` from the prediction (not
        from the estimate): what a channel-mask model is told is missing."""
        return self.active & ~self.from_estimate

    @property
    def substituted(self) -> tuple[str, ...]:
        """Names of the channels substituted at the last :meth:`begin`."""
        return tuple(self.dim_names[j] for j in np.flatnonzero(self.active))


def _siblings(schema: ChannelSchema, allowed: np.ndarray) -> list[list[int]]:
    """For each channel, the substitutable channels substituted with it (itself included)."""
    out = []
    for j, c in enumerate(schema.channels):
        sib = {j}
        for k, o in enumerate(schema.channels):
            if not allowed[k]:
                continue
            if c.joint is not None and o.joint == c.joint and o.role in SENSOR_ROLES and c.role in SENSOR_ROLES:
                sib.add(k)
            if c.role in VECTOR_ROLES and o.role == c.role:
                sib.add(k)
            if c.role in VECTOR_ROLES and o.role in VECTOR_ROLES and c.group and o.group == c.group:
                sib.add(k)  # one device (an IMU's gyro and gravity estimate)
        out.append(sorted(sib))
    return out


# --------------------------------------------------------------------------- response by cause


DEFAULT_TABLE: dict[str, str] = {"sensor": "substitute", "latency": "stand", "actuator": "stand",
                                 "contact": "stand"}  # fmt: skip


@dataclass(frozen=True)
class ResponsePolicy:
    """Cause of an alarm -> safety response. Causes: ``sensor``, ``latency``, ``actuator``,
    ``contact``, ``unknown``; responses: ``substitute``, ``stand``, ``hold``, ``stop``."""

    table: Mapping[str, str] = field(default_factory=lambda: dict(DEFAULT_TABLE))
    """Response per cause; a cause missing here gets ``default``."""
    default: str = "stand"
    """Response for ``unknown`` and for causes the table does not list."""
    jump: float = 4.0
    """A position/velocity or IMU jump (or a left/right pair jumping by opposite amounts) this
    many times the reference's largest is sensor evidence."""
    tracking_ratio: float = 3.0
    """A joint tracking its action target this many times worse than before is actuator evidence."""
    gyro_offset: float = 0.1
    """A change of the gyro/gravity offset (rad/s) this large is sensor evidence."""

    def __post_init__(self) -> None:
        for cause, resp in {**self.table, "unknown": self.default}.items():
            if cause not in CAUSES:
                raise ConfigError(f"ResponsePolicy.table has cause {cause!r}; known: {', '.join(CAUSES)}")
            if resp not in RESPONSES:
                raise ConfigError(f"ResponsePolicy: response {resp!r} for {cause!r}; choose one of "
                                  f"{', '.join(RESPONSES)}")  # fmt: skip

    def response(self, cause: str) -> str:
        """The response for ``cause``."""
        return self.table.get(cause, self.default) if cause != "unknown" else self.default

    def cause(self, checks: Mapping[str, Any] | None, frozen: bool = False) -> tuple[str, list[str]]:
        """The cause the evidence points to, and why. ``checks``: the physical consistency checks
        of the log up to the detection (``rapt.integrations.accommodation.physical_checks``);
        ``frozen``: the staleness guard saw a frozen channel."""
        if frozen:
            return "sensor", ["a channel is frozen (staleness guard)"]
        if not checks:
            return "unknown", ["no physical checks"]
        why: list[str] = []
        rep = checks.get("replayed") or {}
        if rep.get("steps", 0) >= 10:
            return "latency", [f"whole reading repeated with lag {rep.get('lag')} on {rep['steps']} steps"]
        if checks.get("frozen"):
            why.append(f"frozen readings: {checks['frozen'][0]['name']}")
        pv = checks.get("position_velocity") or {}
        if (pv.get("swap") or {}).get("size", 0.0) >= self.jump:
            why.append(f"position/velocity jump by opposite amounts on {pv['swap']['pair']}")
        for row in pv.get("coordinates", []):
            if (row.get("jump") or 0) >= self.jump and (row.get("isolation") or 0) >= 2.0:
                why.append(f"{row['name']}: position jumps without velocity ({row['jump']:.1f}x)")
                break
        imu = checks.get("imu") or {}
        if (imu.get("jump") or 0) >= self.jump and (imu.get("isolation") or 0) >= 2.0:
            why.append(f"gravity direction jumps without gyro rate ({imu['jump']:.1f}x)")
        if (imu.get("gyro_offset") or 0) >= self.gyro_offset:
            why.append(f"gyro offset changed by {imu['gyro_offset']:.2f} rad/s")
        if why:
            return "sensor", why
        tr = checks.get("tracking") or {}
        bad = [r for r in tr.get("joints", []) if (r.get("ratio") or 0) >= self.tracking_ratio]
        if bad:
            return "actuator", [f"{bad[0]['name']} tracks its target {bad[0]['ratio']:.1f}x worse"]
        if (imu.get("gyro_peak") or 0) >= 3.0:
            return "contact", [f"angular-rate peak {imu['gyro_peak']:.1f}x the reference (a shove)"]
        return "unknown", ["no physical relation broke"]


__all__ = ["CAUSES", "ChannelEstimate", "ChannelSubstitution", "ResponsePolicy", "SENSOR_ROLES",
           "SOURCES", "SubstitutionConfig", "envelope"]  # fmt: skip
