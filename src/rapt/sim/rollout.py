"""One closed-loop episode: sense -> (fault) -> policy -> hook -> (fault) -> PD at 200 Hz -> record.

Everything random in an episode comes from its seed through independent streams (nominal
variation, sensor noise, task, fault), so an episode with a fault is identical to the nominal
episode of the same seed up to the fault's onset.
"""

from __future__ import annotations

import copy
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rapt._deps import require
from rapt.sim.assets import TASKS, check_choice
from rapt.sim.faults import Fault, make_fault
from rapt.sim.policies import load_policy
from rapt.sim.randomize import (
    Randomization,
    apply_nominal,
    nominal_for,
    sample_nominal,
    sensor_noise,
)
from rapt.sim.scene import CONTROL_DT, DECIMATION, build_g1
from rapt.sim.sensors import Reading, base_state, monitor_obs, read_true
from rapt.sim.start import initial_state, place_on_floor

COMMAND_PERIOD_S = 10.0
STAND_PROBABILITY = 0.2
FALL_HEIGHT = {"velocity": 0.4, "dance": 0.3}
"""Pelvis height (m) below which the robot has fallen (standing 0.79; the dance squats to ~0.4)."""
FALL_TILT_COS = {"velocity": 0.5, "dance": 0.26}
"""Fallen when the pelvis z axis is more than 60 (walking) / 75 (dancing) degrees from vertical."""


@dataclass
class StepInfo:
    """What a per-step hook sees at control step ``t`` (before the action is applied).

    obs: (D,) monitor observation (what the sensors report), action: (29,) raw policy output.
    """

    t: int
    time: float
    obs: np.ndarray
    policy_obs: np.ndarray
    action: np.ndarray
    fault_active: bool
    data: Any


@dataclass
class HookResponse:
    """Returned by ``on_step`` to take over: replace the action and/or end the episode."""

    action: np.ndarray | None = None
    stop: bool = False


@dataclass
class EpisodeRecord:
    """Arrays of one episode (T control steps at 50 Hz) and its metadata."""

    obs: np.ndarray
    obs_clean: np.ndarray
    policy_obs: np.ndarray
    actions: np.ndarray
    base_state: np.ndarray
    step_labels: np.ndarray
    fault: str
    onset: int
    fall_step: int
    meta: dict[str, Any] = field(default_factory=dict)


def _streams(seed: int) -> dict[str, np.random.Generator]:
    kids = np.random.SeedSequence(int(seed)).spawn(4)
    names = ("nominal", "noise", "task", "fault")
    return dict(zip(names, map(np.random.default_rng, kids), strict=True))


class Simulator:
    """A G1 and one policy, reused across episodes (each episode gets a fresh model copy).

    ``robot_model``: the MJCF the robot is built from, ``holosoma`` (default, the policies' own
    sim2sim model) or ``mjlab`` (a second model of the same robot: a model-to-model gap; see
    :func:`rapt.sim.scene.build_g1`).
    """

    def __init__(
        self,
        task: str = "velocity",
        policy: str = "ppo",
        visual: bool = False,
        robot_model: str = "holosoma",
    ):
        check_choice("task", task, TASKS)
        self.mujoco = require("mujoco", extra="sim", purpose="rapt.sim")
        self.task, self.policy_name = task, policy
        self.robot_model = robot_model
        self.g1 = build_g1(visual=visual, model=robot_model)
        self.policy = load_policy(task, policy, self.g1)

    def run(
        self,
        seed: int,
        seconds: float = 10.0,
        fault: str | Fault | None = None,
        randomization: Randomization | None = None,
        stop_on_fall: bool = True,
        on_step: Callable[[StepInfo], HookResponse | np.ndarray | None] | None = None,
        onset: int | None = None,
        severity: float | None = None,
    ) -> EpisodeRecord:
        """Run one episode of ``seconds`` (50 Hz steps) and return its record."""
        mj = self.mujoco
        cfg = randomization or nominal_for(self.task)
        n = int(round(seconds / CONTROL_DT))
        rng = _streams(seed)
        self.model = copy.deepcopy(self.g1.model)
        self.data = data = mj.MjData(self.model)
        self.kp, self.kd = self.policy.kp.copy(), self.policy.kd.copy()
        self.fault_rng = rng["fault"]
        nominal = sample_nominal(cfg, rng["nominal"], n)
        apply_nominal(self, nominal)
        pushes = {p[0]: p[1:] for p in nominal.get("pushes", [])}
        delay = deque(maxlen=1 + nominal.get("action_delay", 0))

        if isinstance(fault, str) and fault != "none":
            fault = make_fault(fault, rng["fault"], n, onset=onset, severity=severity)
        elif not isinstance(fault, Fault):
            fault = None
        if fault is not None:
            fault.bind(self)

        g1, pol = self.g1, self.policy
        if pol.task == "velocity":
            pol.reset()
        qpos, qvel, frame = initial_state(g1, pol, rng["task"], n)
        if fault is not None:
            fault.init_state(qpos, qvel)
        data.qpos[:], data.qvel[:] = qpos, qvel
        place_on_floor(g1, self.model, data)

        velocity = pol.task == "velocity"
        last = np.zeros(29)
        rec: dict[str, list] = {k: [] for k in ("obs", "clean", "pobs", "act", "base", "lab")}
        fall_step = -1
        for t in range(n):
            if velocity and t % int(COMMAND_PERIOD_S / CONTROL_DT) == 0:
                cmd = rng["task"].uniform(-1.0, 1.0, 3)
                pol.command = cmd * (rng["task"].uniform() >= STAND_PROBABILITY)
            if fault is not None:
                fault.begin(t)
            true = read_true(g1, data)
            sensed = _add_noise(true, sensor_noise(cfg, rng["noise"]))
            if fault is not None:
                sensed = fault.sense(sensed, t)
            pobs = pol.observe(sensed, last)
            action = pol.act(pobs)
            cmd = pol.command.copy() if velocity else None
            obs = monitor_obs(sensed, cmd, last)
            active = bool(fault is not None and fault.active(t))
            if on_step is not None:
                reply = on_step(StepInfo(t, t * CONTROL_DT, obs, pobs[0], action, active, data))
                if isinstance(reply, np.ndarray):
                    reply = HookResponse(action=reply)
                if reply is not None and reply.action is not None:
                    action = np.asarray(reply.action, float)
                if reply is not None and reply.stop:
                    break
            rec["obs"].append(obs)
            rec["clean"].append(monitor_obs(true, cmd, last))
            rec["pobs"].append(pobs[0])
            rec["act"].append(action.astype(np.float32))
            rec["base"].append(base_state(data).astype(np.float32))
            rec["lab"].append(active)

            delay.append(action)
            applied = delay[0] if fault is None else fault.command(delay[0], t)
            target = pol.target(applied)
            if t in pushes:
                data.qvel[0:2] += pushes[t]
            self._physics(target, fault, t)
            last = action
            if fall_step < 0 and self._fallen():
                fall_step = t
                if stop_on_fall:
                    break

        meta = {
            "seed": int(seed), "task": self.task, "policy": self.policy_name,
            "seconds": float(seconds), "start_frame": frame, "fall_step": fall_step,
            "fell": fall_step >= 0, "randomized": cfg.enabled,
            "nominal": {k: v for k, v in nominal.items() if k != "gain_scale"},
            "fault_params": fault.record() if fault is not None else {},
        }  # fmt: skip
        if self.robot_model != "holosoma":  # the default model's records stay as they were
            meta["robot_model"] = self.robot_model
        return EpisodeRecord(
            obs=np.array(rec["obs"], np.float32).reshape(len(rec["obs"]), -1),
            obs_clean=np.array(rec["clean"], np.float32).reshape(len(rec["obs"]), -1),
            policy_obs=np.array(rec["pobs"], np.float32).reshape(len(rec["obs"]), -1),
            actions=np.array(rec["act"], np.float32).reshape(len(rec["obs"]), 29),
            base_state=np.array(rec["base"], np.float32).reshape(len(rec["obs"]), 13),
            step_labels=np.array(rec["lab"], np.int8),
            fault=fault.name if fault is not None else "none",
            onset=fault.onset if fault is not None else -1,
            fall_step=fall_step,
            meta=meta,
        )

    def _physics(self, target: np.ndarray, fault: Fault | None, t: int) -> None:
        """Four 200 Hz steps of PD control from the true joint state."""
        mj, m, d, g1 = self.mujoco, self.model, self.data, self.g1
        wrench = fault.wrench(t) if fault is not None else None
        d.xfrc_applied[:] = 0.0
        if wrench is not None:
            d.xfrc_applied[wrench[0]] = wrench[1]
        for _ in range(DECIMATION):
            tau = self.kp * (target - d.qpos[g1.qpos_adr]) - self.kd * d.qvel[g1.dof_adr]
            if fault is not None:
                tau = fault.torque(tau, t)
            d.ctrl[g1.act_ids] = np.clip(tau, -g1.effort, g1.effort)
            mj.mj_step(m, d)

    def _fallen(self) -> bool:
        """Pelvis low, tilted too far, or a non-foot body (not shin/foot) touching the floor."""
        d, g1 = self.data, self.g1
        if d.qpos[2] < FALL_HEIGHT[self.task]:
            return True
        w, x, y, _ = d.qpos[3:7]
        if 1 - 2 * (x * x + y * y) < FALL_TILT_COS[self.task]:  # z-z entry of the pelvis rotation
            return True
        if d.ncon:
            geoms = d.contact.geom[: d.ncon]
            on_floor = (geoms == g1.floor).any(axis=1)
            if on_floor.any() and np.isin(geoms[on_floor], g1.fall_geoms).any():
                return True
        return False


def _add_noise(r: Reading, u: np.ndarray | None) -> Reading:
    if u is None:
        return r.copy()
    return Reading(r.quat.copy(), r.gyro + u[:3], r.q + u[3:32], r.dq + u[32:])
