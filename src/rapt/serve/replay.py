"""Publish recorded G1 episodes on a DDS bus as a robot and its policy would (tests, benchmarks).

For each control step of an episode in the simulator's layout: ``rt/cmd_vel`` (velocity task),
then ``rt/lowstate``, then the answering ``rt/lowcmd`` (targets q0 + scale * action), each state
repeated ``state_hz / control_hz`` times (with the command after each repeat, like a 500 Hz
control loop holding a 50 Hz policy's targets).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from rapt.robot_io.unitree import G1_DEFAULT_POSE
from rapt.serve import codec, dds, idl
from rapt.serve.g1 import (
    LOCO_ACTION_SCALE,
    lowcmd_from_targets,
    lowstate_from_obs,
    twist_from_command,
)


@dataclass
class Published:
    """What was sent: per state message its tick, episode step and wall time (ns, realtime)."""

    ticks: list[int] = field(default_factory=list)
    steps: list[int] = field(default_factory=list)
    times_ns: list[int] = field(default_factory=list)


class Replay:
    """A publisher of rt/lowstate, rt/lowcmd and rt/cmd_vel on ``bus``."""

    def __init__(self, bus: dds.Bus, action_scale: float = LOCO_ACTION_SCALE) -> None:
        self.bus, self.scale = bus, action_scale
        self.state_w = bus.writer("rt/lowstate", idl.LowState_, reliable=False, depth=64)
        self.cmd_w = bus.writer("rt/lowcmd", idl.LowCmd_, reliable=False, depth=64)
        self.twist_w = bus.writer("rt/cmd_vel", idl.Twist_, depth=8)

    def wait_for_readers(self, n: int = 1, timeout_s: float = 30.0) -> None:
        t0 = time.monotonic()
        while dds.matched(self.state_w) < n or dds.matched(self.cmd_w) < n:
            if time.monotonic() - t0 > timeout_s:
                raise TimeoutError(f"no rt/lowstate + rt/lowcmd reader after {timeout_s:.0f} s")
            time.sleep(0.01)

    def run(self, obs: np.ndarray, actions: np.ndarray, dim_names: list[str],
            state_hz: float = 50.0, control_hz: float = 50.0,
            edit: Callable[[int, np.ndarray], None] | None = None) -> Published:
        """Publish every step in real time; ``edit(step, lowstate_record)`` may corrupt a state
        (it is re-sealed only if ``edit`` does not touch ``crc``)."""
        col = {n: i for i, n in enumerate(dim_names)}
        has_cmd = "cmd_vx" in col
        repeat = max(1, round(state_hz / control_hz))
        kp = np.full(29, 40.0)
        kd = np.full(29, 1.0)
        out = Published()
        period = 1.0 / (control_hz * repeat)
        t0 = time.monotonic()
        k = 0
        for t in range(obs.shape[0]):
            q_target = G1_DEFAULT_POSE + self.scale * actions[t].astype(np.float64)
            cmd = codec.encode(idl.LowCmd_, lowcmd_from_targets(q_target, kp, kd))
            if has_cmd:
                self.twist_w.write(twist_from_command(obs[t, [col["cmd_vx"], col["cmd_vy"], col["cmd_yaw"]]]))
            for _ in range(repeat):
                delay = t0 + k * period - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                tick = k * round(1000 / (control_hz * repeat))
                rec = lowstate_from_obs(obs[t], col, tick)
                if edit is not None:
                    crc = int(rec["crc"])
                    edit(t, rec)
                    if int(rec["crc"]) == crc:
                        codec.seal(rec)
                now = time.time_ns()
                dds.write_raw(self.state_w, codec.encode(idl.LowState_, rec), now)
                dds.write_raw(self.cmd_w, cmd, now + 1000)
                out.ticks.append(tick)
                out.steps.append(t)
                out.times_ns.append(now)
                k += 1
        return out


@dataclass
class Heard:
    """One verdict as received: the message, its source time and the local receive time (ns)."""

    verdict: idl.Verdict_
    sent_ns: int
    received_ns: int


class VerdictListener:
    """Collects rt/rapt/verdict (and optionally rt/lowcmd, rt/rapt/alarm) in a background thread."""

    def __init__(self, bus: dds.Bus, lowcmd: bool = False, alarm: bool = False,
                 diagnostics: bool = False) -> None:
        import threading

        from cyclonedds.core import GuardCondition, WaitSet

        self.verdict_r = bus.reader("rt/rapt/verdict", idl.Verdict_, reliable=True, depth=4096)
        self.cmd_r = bus.reader("rt/lowcmd", idl.LowCmd_, depth=256) if lowcmd else None
        self.alarm_r = bus.reader("rt/rapt/alarm", idl.Alarm_, reliable=True, depth=4) if alarm else None
        self.diag_r = (bus.reader("rt/diagnostics", idl.DiagnosticArray_, reliable=True, depth=4096)
                       if diagnostics else None)
        self.heard: list[Heard] = []
        self.diagnostics: list[idl.DiagnosticArray_] = []
        self.lowcmds: list[np.ndarray] = []
        self.alarms: list[idl.Alarm_] = []
        self._ws = WaitSet(bus.participant)
        for r in (self.verdict_r, self.cmd_r, self.alarm_r, self.diag_r):
            if r is not None:
                self._ws.attach(dds.condition(r))
        self._guard = GuardCondition(bus.participant)
        self._ws.attach(self._guard)
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._guard.read():
            self._ws.wait(int(0.05e9))
            for v in dds.take_valid(self.verdict_r, 512):
                self.heard.append(Heard(v, v.sample_info.source_timestamp, time.time_ns()))
            if self.cmd_r is not None:
                self.lowcmds += [codec.decode(idl.LowCmd_, d) for d, _ in dds.take_raw(self.cmd_r)]
            if self.alarm_r is not None:
                self.alarms += dds.take_valid(self.alarm_r, 4)
            if self.diag_r is not None:
                self.diagnostics += dds.take_valid(self.diag_r, 512)

    def close(self) -> None:
        self._guard.set(True)
        self._thread.join(timeout=5)

    def scored(self) -> list[idl.Verdict_]:
        """Verdicts of scored states (not watchdog or bad-input verdicts)."""
        return [h.verdict for h in self.heard
                if not h.verdict.data_quality.startswith(("stale", "crc", "decode"))]
