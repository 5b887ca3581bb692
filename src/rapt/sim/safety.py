"""The monitor in the loop of the G1 simulator, with a safety response on alarm.

    sim = Simulator("velocity", "ppo")
    guard = MonitorInTheLoop(Monitor.from_checkpoint("monitor/"), sim, response="substitute",
                             schema=channel_schema("velocity"))
    record = sim.run(seed, 20.0, fault="frozen_sensor", on_step=guard)

Responses:

* ``substitute`` (velocity task): sensor-fault accommodation. Channels the monitor names (local
  or range gate), or that its staleness statistics find frozen, are replaced by the monitor's own
  prediction, clamped into the channel envelope, for the policy and for the monitor's next input
  (:mod:`rapt.monitor.substitute`). When a substitution passes its bound, too many channels are
  flagged, or an alarm names no sensor channel within ``name_within_s``, it escalates to
  ``fallback`` (default ``stand``; an ongoing substitution continues under it). With
  ``estimate=True`` the IMU channels (gyro, gravity) come from the kinematic orientation estimate
  (:mod:`rapt.monitor.orientation`) instead of the prediction; the joints keep the prediction.
  With a monitor trained with channel masking (``rapt train --channel-mask``), the channels
  substituted from the prediction enter the model as missing, so it predicts them from the
  healthy channels rather than open loop (``SubstitutionConfig.reconstruct``).
* ``auto``: the response by cause: 0.5 s after the first alarm (substituting meanwhile) the
  physical consistency checks of the log so far pick a cause, and the
  :class:`~rapt.monitor.substitute.ResponsePolicy` table its response (sensor -> ``substitute``,
  actuator/contact/latency -> ``stand`` by default); a frozen channel is a sensor cause at once.
* ``stand`` (velocity task): keep the policy in control but command zero velocity, so it stops
  walking and balances in place.
* ``hold``: stop following the policy and hold the default pose, with the PD damping raised
  ``damping_gain`` times. Mid-stride this often fells a walking G1 (the default pose is not a
  balance controller); it suits a robot that is standing or supported.
* ``stop``: end the episode at the alarm (an emergency stop; the record ends there).
* ``compensate``: no response to an alarm but latency compensation (below).

Observation latency (``latency="model"`` or ``"first_order"``, velocity task, with any
response): a :class:`~rapt.monitor.latency.LatencyCompensator` watches every raw reading; once a
replay shows the readings are late, the policy gets the reading brought back to the present
(``model``: the monitor's forward model rolled over the lag with the actions applied since, a
Smith predictor; ``first_order``: positions carried on by their velocities, gravity turned by
the gyro) instead of substituted channels. The monitor keeps scoring the raw reading.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from rapt.channels import ChannelSchema
from rapt.errors import ConfigError
from rapt.integrations.accommodation import evidence_at_detection
from rapt.monitor import Monitor
from rapt.monitor.latency import LatencyCompensator, ModelPredictor
from rapt.monitor.substitute import ChannelSubstitution, ResponsePolicy, SubstitutionConfig
from rapt.sim.rollout import HookResponse, Simulator, StepInfo
from rapt.sim.scene import CONTROL_DT, DEFAULT_POSE, JOINTS
from rapt.sim.sensors import action_names

RESPONSES = ("substitute", "auto", "stand", "hold", "stop", "compensate")
LATENCY = ("model", "first_order")
DECIDE_S = 0.5
"""``auto``: the cause is decided this long after the alarm (the checks need 0.3 s + 10 steps)."""

# where the loco policy's input (rapt.sim.policies.LocoPolicy.observe) holds each sensor term
_LOCO_GYRO, _LOCO_Q, _LOCO_DQ, _LOCO_GRAV = slice(29, 32), slice(37, 66), slice(66, 95), slice(95, 98)
_LOCO_SCALE = {"gyro": 0.25, "joint_vel": 0.05}


class MonitorInTheLoop:
    """``on_step`` hook: steps the monitor on every control step, responds to its alarms.

    Args:
        monitor: a calibrated forward-dynamics :class:`~rapt.monitor.Monitor`.
        sim: the simulator whose policy is guarded.
        response: see the module docstring.
        damping_gain: PD damping factor of ``hold``.
        schema: the channel schema (roles, declared envelope) of ``substitute``/``auto``; default:
            the simulator's (:func:`rapt.sim.sensors.channel_schema`). Channels without a declared
            envelope are clamped into the calibration's range bounds.
        substitution: timing of ``substitute`` (:class:`SubstitutionConfig`).
        policy: the cause -> response table of ``auto``.
        fallback: the response a substitution escalates to (``stand``, ``hold`` or ``stop``).
        name_within_s: an alarm that names no substitutable channel this long escalates.
        estimate: the source of the IMU channels when they are substituted: ``True`` for the
            G1's kinematic orientation (:func:`orientation_estimate`), a
            :class:`~rapt.monitor.substitute.ChannelEstimate`, or ``False`` (the prediction).
        latency: compensate observation latency (module docstring): ``model``, ``first_order``
            or None (off).
    """

    def __init__(self, monitor: Monitor, sim: Simulator,
                 response: Literal["substitute", "auto", "stand", "hold", "stop"] = "stand",
                 damping_gain: float = 3.0, schema: ChannelSchema | None = None,
                 substitution: SubstitutionConfig | None = None,
                 policy: ResponsePolicy | None = None,
                 fallback: Literal["stand", "hold", "stop"] = "stand",
                 name_within_s: float = 0.5, estimate=False,
                 latency: Literal["model", "first_order"] | None = None) -> None:  # fmt: skip
        if response not in RESPONSES:
            raise ConfigError(f"response={response!r}; choose one of {RESPONSES}")
        if latency is not None and latency not in LATENCY:
            raise ConfigError(f"latency={latency!r}; choose model, first_order or None (off)")
        if (latency is not None or response == "compensate") and sim.task != "velocity":
            raise ConfigError(f"latency compensation needs the velocity task (its policy input "
                              f"is rebuilt from the corrected reading); got {sim.task!r}")  # fmt: skip
        if fallback not in ("stand", "hold", "stop"):
            raise ConfigError(f"fallback={fallback!r}; choose one of stand, hold, stop")
        self.monitor, self.sim, self.response, self.damping_gain = monitor, sim, response, damping_gain
        self.fallback, self.policy = fallback, policy or ResponsePolicy()
        self.sub: ChannelSubstitution | None = None
        if schema is None and (latency is not None or response in ("substitute", "auto",
                                                                   "compensate")):
            from rapt.sim.sensors import channel_schema

            schema = channel_schema(sim.task, sim.g1)
        self.schema = schema
        self.latency: LatencyCompensator | None = None
        """Finds observation latency from replayed readings (``auto``, ``compensate`` or a
        ``latency`` source given) and, with a source, brings the readings to the present."""
        if latency is None and response == "compensate":
            latency = "model"
        self._compensate = latency is not None
        if latency is not None or response == "auto":
            pred = ModelPredictor(monitor.scorer) if latency == "model" else None
            self.latency = LatencyCompensator(schema, CONTROL_DT, predictor=pred)
        if response in ("substitute", "auto"):
            if sim.task != "velocity":
                raise ConfigError(f"response={response!r} needs the velocity task (its policy input "
                                  f"is rebuilt from the corrected reading); got {sim.task!r}")  # fmt: skip
            if estimate is True:
                estimate = orientation_estimate(sim, schema)
            self.sub = ChannelSubstitution.from_monitor(monitor, schema, substitution, CONTROL_DT,
                                                        estimate=estimate or None)  # fmt: skip
            d = len(monitor.dim_names)
            self._mu, self._sd = np.zeros(d, np.float32), np.zeros(d, np.float32)
        self._reconstruct = (self.sub is not None and self.sub.config.reconstruct
                             and getattr(monitor, "channel_mask", False))  # fmt: skip
        # a frozen channel is sensor evidence on its own: substitute it before any alarm
        self._sensor_mode = "substitute" if response == "substitute" else self.policy.response("sensor")
        self.name_within = int(round(name_within_s / CONTROL_DT))
        self._reset()

    def _reset(self) -> None:
        self.alarm_step: int | None = None
        """The first alarm's step (None: no alarm)."""
        self.verdict = None
        self.mode: str | None = None
        """The response in force: None (nothing yet), ``substitute`` or a fallback."""
        self.cause: tuple[str, list[str]] | None = None
        """``auto``: the cause picked at the first alarm, with the evidence."""
        self.escalation_step: int | None = None
        self.first_substitution: int | None = None
        self._decide_at: int | None = None
        self._sub_on = self.sub is not None and self._sensor_mode == "substitute"
        self._log_obs: list[np.ndarray] = []
        self._log_act: list[np.ndarray] = []
        self._steps: list[bool] = []
        if self.sub is not None:
            self.sub.reset()
        if self.latency is not None:
            self.latency.reset()
        self.latency_step: int | None = None
        """The step at which the readings were found late (None: never)."""

    def __call__(self, info: StepInfo) -> HookResponse | None:
        if info.t == 0:
            self.monitor.reset()
            self._reset()
        obs, action, changed = info.obs, info.action, False
        late = False
        if self.latency is not None:
            present = self.latency.update(info.obs)
            late = self.latency.lag > 0 and not self.latency.too_late
            if late and self.latency_step is None:
                self.latency_step = info.t
                if self.response == "auto":  # a replay is latency evidence on its own
                    self.cause = ("latency", [f"readings replayed {self.latency.lag} step(s) "
                                              "late"])  # fmt: skip
                    self._decide_at = None
                    self._sub_on = False
                    self.mode = self._start(self.policy.response("latency"))
            if late and self._compensate:  # every channel late: the present from the predictor
                action = self.sim.policy.act(self._policy_input(info.policy_obs, present)[None])
                changed = True
        if self._sub_on and not late:
            mean = self.monitor.predict_next(self._mu)
            std = self.monitor.prediction_std(self._sd)
            obs = self.sub.begin(info.obs, mean, std)
            if self.sub.active.any():
                if self.first_substitution is None:
                    self.first_substitution = info.t
                    if self.mode is None:
                        self.mode = "substitute"
                        if self.response == "auto":
                            self.cause = ("sensor", ["a channel is frozen (staleness guard)"])
                action = self.sim.policy.act(self._policy_input(info.policy_obs, obs)[None])
                changed = True
            if self.sub.escalated and self.escalation_step is None:
                self._escalate(info.t)
        self._steps.append(changed)
        if self.response == "auto":
            self._log_obs.append(info.obs)
            self._log_act.append(np.asarray(action, np.float32))
        kw = {}
        if (self._reconstruct and self.sub is not None and self._sub_on and not late
                and self.sub.active.any()):  # cross-channel reconstruction
            kw["missing"] = self.sub.predicted
        v = self.monitor.step(obs, np.asarray(action, np.float32), **kw)
        if v.is_anomaly and self.alarm_step is None:
            self.alarm_step, self.verdict = info.t, v
            if self.mode is None:
                self.mode = self._first_response(info.t)
                self._sub_on = self._sub_on and self.mode == "substitute"
        if self._decide_at is not None and info.t >= self._decide_at:
            self._decide(info.t)
        if self.mode == "substitute" and self.sub is not None:
            self.sub.observe(v)
            quiet = self.first_substitution is None
            if quiet and self.alarm_step is not None and info.t - self.alarm_step >= self.name_within:
                self._escalate(info.t)
        reply = self._apply(info, action if changed else None)
        if self.latency is not None:
            applied = reply.action if reply is not None and reply.action is not None else action
            self.latency.record_action(np.asarray(applied, np.float32))
        return reply

    def _first_response(self, t: int) -> str:
        if self.response == "compensate":
            return "compensate"
        if self.response != "auto":
            if self.response == "hold":
                self.sim.kd = self.sim.kd * self.damping_gain
            return self.response
        if self.sub.guard is not None and self.sub.guard.frozen.any():
            self.cause = ("sensor", ["a channel is frozen (staleness guard)"])
            return self._start(self.policy.response("sensor"))
        # the checks see the log up to 0.3 s before its end: decide DECIDE_S after the alarm,
        # substituting what the monitor named meanwhile when sensors are substituted at all
        self._decide_at = t + int(round(DECIDE_S / CONTROL_DT))
        return "substitute" if self._sensor_mode == "substitute" else self._start(self.policy.default)

    def _decide(self, t: int) -> None:
        self._decide_at = None
        cause, why, named = evidence_at_detection(np.asarray(self._log_obs),
                                                  np.asarray(self._log_act), self.sub.schema,
                                                  action_names(), CONTROL_DT, self.alarm_step,
                                                  self.policy)  # fmt: skip
        self.cause = (cause, why)
        mode = self.policy.response(cause)
        if mode != self.mode:
            self._sub_on = mode == "substitute"
            self.mode = self._start(mode)
        if mode == "substitute":  # the checks name channels too (the IMU on a tilt jump, ...)
            self.sub.flag(named)

    def _start(self, mode: str) -> str:
        if mode == "hold":
            self.sim.kd = self.sim.kd * self.damping_gain
        return mode

    def _escalate(self, t: int) -> None:
        self.escalation_step = t
        if self.fallback == "hold" and self.mode != "hold":
            self.sim.kd = self.sim.kd * self.damping_gain
        self.mode = self.fallback

    def _apply(self, info: StepInfo, action: np.ndarray | None) -> HookResponse | None:
        if self.mode == "stand":
            self.sim.policy.command = np.zeros(3)  # also undoes a command resampled this step
        elif self.mode == "stop":
            return HookResponse(stop=True)
        elif self.mode == "hold":
            return HookResponse(action=np.zeros_like(info.action))  # q* = default pose
        return None if action is None else HookResponse(action=action)

    def _policy_input(self, policy_obs: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """The loco policy's input with its sensor terms taken from the corrected reading."""
        p = np.array(policy_obs, np.float32)
        s = self.schema
        terms = (("gyro", _LOCO_GYRO), ("gravity", _LOCO_GRAV), ("joint_pos", _LOCO_Q),
                 ("joint_vel", _LOCO_DQ))  # fmt: skip
        for role, sl in terms:
            idx = s.indices(role)
            p[sl] = _LOCO_SCALE.get(role, 1.0) * obs[idx]
        return p

    @property
    def steps_substituted(self) -> np.ndarray:
        """(T,) bool: the steps of the last episode on which a channel was substituted."""
        return np.asarray(self._steps, bool)


def orientation_estimate(sim: Simulator, schema: ChannelSchema | None = None, config=None):
    """The kinematic orientation estimate of the simulated G1 (its MJCF, the default pose the
    observation's joint positions are relative to), on ``schema``'s channels."""
    from rapt.monitor.orientation import OrientationEstimator
    from rapt.sim.sensors import channel_schema

    schema = schema or channel_schema(sim.task, sim.g1)
    return OrientationEstimator(sim.g1.model, schema, dict(zip(JOINTS, DEFAULT_POSE.tolist())),
                                dt=CONTROL_DT, config=config)  # fmt: skip
