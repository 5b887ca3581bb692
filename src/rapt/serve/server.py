"""``rapt serve``: the monitor on the robot's DDS bus, with a watchdog and an opt-in safety action.

One thread, one WaitSet. Each wake takes everything the readers hold, handles it in source-time
order, then checks the deadlines::

    rt/lowstate --decode, CRC--> every N-th state (monitor rate) --> pending state
    rt/lowcmd  --decode, CRC--> the command answering the pending state --> Monitor.step
                                                          --> rt/rapt/verdict (+ rt/diagnostics)
    watchdog: no good state for stale_after periods --> a ``stale`` verdict every period,
              and the monitor resets when the stream comes back (as at a gap in a log)

Every N-th state after a gap is a monitor tick, N = round(state rate / monitor rate), so a
500 Hz stream is scored at 50 Hz (the zero-order hold of offline scoring). The state rate is
``state_hz`` (500 on a G1), or, when it is None, measured from the source timestamps over the
first monitor period of each segment (at least ``RATE_PROBE`` intervals; those states only
measure, scoring starts after them). Counting messages instead of reading clocks keeps the
decimation exact when a publisher catches up after a hiccup; a publisher that bursts during the
measurement makes it wrong, so give the rate when you know it.

A forward-dynamics monitor judges (state, action taken after it): the tick waits for the first
LowCmd_ written at or after the state, for at most ``command_wait`` periods, then scores with the
previous command (counted as late). Ticks waiting for their command queue up in source-time order,
and a command answers the newest waiting state written before it (older ones are late), so a
command that reaches this process after the next state, as a busy publisher's can, is still
paired with the state it answered.
"""

from __future__ import annotations

import math
import os
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from rapt.errors import ConfigError

SAFETY = ("off", "flag", "damp")
RATE_PROBE = 3
"""Fewest state intervals measured at the start of a segment when ``state_hz`` is not given."""
HISTORY = 512
"""Samples each state and command reader keeps between wakes (1 s at 500 Hz)."""
WAKE_NS = 100_000_000
"""Longest single wait on the bus (100 ms), so that SIGINT/SIGTERM stop the server promptly."""


@dataclass(frozen=True)
class ServeConfig:
    """How ``rapt serve`` listens, judges and reacts."""

    domain: int = 0
    """DDS domain id (the G1 uses 0)."""
    interface: str | None = None
    """Network interface to use (``lo``, ``eth0``); None: Cyclone's choice or CYCLONEDDS_URI."""
    mapping: str = "g1"
    """robot_io mapping YAML, or ``g1`` (built in; ``g1-dance`` without the velocity command)."""
    action_scale: float = 0.25
    """LowCmd_ position target = q0 + action_scale * raw action (0.25: G1 velocity policies)."""
    state_hz: float | None = 500.0
    """Rate of rt/lowstate (a G1 publishes at 500 Hz); None: measured at each segment start."""
    stale_after: float = 1.5
    """Monitor periods without a good state (or command) before a ``stale`` verdict."""
    command_wait: float = 0.5
    """Monitor periods a tick waits for its LowCmd_ before scoring with the previous one."""
    check_crc: bool = True
    """Flag LowState_ / drop LowCmd_ messages whose CRC is wrong."""
    safety: Literal["off", "flag", "damp"] = "off"
    """On the first alarm: nothing; raise rt/rapt/alarm; or also publish damping LowCmd_."""
    damping_kd: float = 3.0
    """Damping (N m s/rad) of the safety command, all joints; stiffness is 0."""
    diagnostics: bool = False
    """Also publish diagnostic_msgs/DiagnosticArray on rt/diagnostics (ROS 2: /diagnostics)."""
    warn_risk: float = 0.7
    """Diagnostics level WARN from this risk on."""
    duration_s: float | None = None
    """Stop after this long (tests, benchmarks); None: until stopped."""
    record: Path | None = None
    """Write what was scored (obs, actions, verdicts) to this .npz when stopping."""
    backend: str = "auto"
    """Monitor backend (auto, fused, numpy)."""

    def __post_init__(self) -> None:
        if self.safety not in SAFETY:
            raise ConfigError(f"safety={self.safety!r}; choose one of {', '.join(SAFETY)}")
        if self.state_hz is not None and not self.state_hz > 0:
            raise ConfigError(f"state_hz={self.state_hz!r} must be > 0 (or None to measure it)")
        for name in ("action_scale", "stale_after", "command_wait"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{name}={getattr(self, name)!r} must be > 0")
        if self.safety == "damp" and not self.damping_kd > 0:
            raise ConfigError(f"damping_kd={self.damping_kd!r} must be > 0 for safety='damp'")


@dataclass
class ServeStats:
    """Counters since start (also carried by every verdict)."""

    verdicts: int = 0
    scored: int = 0
    states_received: int = 0
    bad_messages: int = 0
    deadline_misses: int = 0
    late_commands: int = 0
    stale_verdicts: int = 0
    alarms: int = 0
    damping_sent: int = 0
    step_us: deque = field(default_factory=lambda: deque(maxlen=100_000))
    """Monitor.step wall times (µs) of the most recent ticks (bounded: rapt serve runs for days)."""

    def summary(self) -> dict:
        s = np.asarray(self.step_us) if self.step_us else np.zeros(1)
        d = {k: v for k, v in vars(self).items() if k != "step_us"}
        d["step_us_median"] = float(np.median(s))
        d["step_us_p99"] = float(np.percentile(s, 99))
        return d


@dataclass
class _Pending:
    state: np.ndarray
    stamp_ns: int
    recv_ns: int


def _load_mapping(spec: str):
    from rapt.robot_io.mapping import load_mapping
    from rapt.robot_io.unitree import g1_mapping

    if spec == "g1":
        return g1_mapping(command=True)
    if spec == "g1-dance":
        return g1_mapping(command=False)
    if not Path(spec).exists():
        raise ConfigError(f"--mapping {spec!r}: no such file; use g1, g1-dance or a mapping YAML")
    return load_mapping(spec)


class Server:
    """The served monitor. ``run()`` blocks until ``stop()``, a signal or ``duration_s``."""

    def __init__(self, checkpoint: str | os.PathLike, cfg: ServeConfig, log=print) -> None:
        from cyclonedds.core import GuardCondition, WaitSet

        from rapt.checkpoint import Checkpoint
        from rapt.monitor import Monitor
        from rapt.serve import dds, idl
        from rapt.serve.g1 import G1Layout

        self.cfg, self.log = cfg, log
        ck = Checkpoint.load(checkpoint)
        self.period_ns = int(round(ck.dt * 1e9))
        self.monitor = Monitor.from_checkpoint(checkpoint, backend=cfg.backend)
        self.layout = G1Layout(_load_mapping(cfg.mapping), ck.dim_names, ck.action_names,
                               cfg.action_scale)
        self.bus = dds.Bus(cfg.domain, cfg.interface)
        # a second of the G1's 500 Hz stream: a process the OS pauses that long loses nothing
        self.state_r = self.bus.reader("rt/lowstate", idl.LowState_, depth=HISTORY)
        self.ws = WaitSet(self.bus.participant)
        self.ws.attach(dds.condition(self.state_r))
        self.cmd_r = self.twist_r = None
        if self.layout.needs_lowcmd:
            self.cmd_r = self.bus.reader("rt/lowcmd", idl.LowCmd_, depth=HISTORY)
            self.ws.attach(dds.condition(self.cmd_r))
        if self.layout.needs_command:
            self.twist_r = self.bus.reader("rt/cmd_vel", idl.Twist_, depth=4)
            self.ws.attach(dds.condition(self.twist_r))
        self.verdict_w = self.bus.writer("rt/rapt/verdict", idl.Verdict_, depth=256)
        self.diag_w = self.bus.writer("rt/diagnostics", idl.DiagnosticArray_) if cfg.diagnostics else None
        self.alarm_w = (self.bus.writer("rt/rapt/alarm", idl.Alarm_, depth=1, transient=True)
                        if cfg.safety != "off" else None)
        # reliable: it reaches both reliable and best-effort rt/lowcmd readers
        self.damp_w = self.bus.writer("rt/lowcmd", idl.LowCmd_, reliable=True, depth=4) \
            if cfg.safety == "damp" else None
        self.guard = GuardCondition(self.bus.participant)
        self.ws.attach(self.guard)
        self.stats = ServeStats()
        self.latched = False
        self.last_state_ns = self.last_cmd_ns = time.monotonic_ns()
        self.last_cmd: np.ndarray | None = None
        self.twist = None
        self.latest_state: np.ndarray | None = None
        self._rec: dict[str, list] = {k: [] for k in ("obs", "act", "tick", "stamp", "risk",
                                                      "is_anomaly", "data_quality", "t", "late")}
        self._reset_stream()

    # ---- state ------------------------------------------------------------------------
    def _reset_stream(self) -> None:
        self.in_gap = True
        self.pending: deque[_Pending] = deque()
        self.early: deque[tuple[int, np.ndarray]] = deque(maxlen=16)
        """Commands that answered no waiting state yet (one may arrive before its state)."""
        self.count = 0
        self.every = self._every(self.cfg.state_hz) if self.cfg.state_hz else None
        self.probe: list[int] = []

    def _every(self, state_hz: float) -> int:
        return max(1, round(state_hz * self.period_ns / 1e9))

    def stop(self) -> None:
        """Ask ``run()`` to return (thread- and signal-safe)."""
        self.guard.set(True)

    # ---- output -----------------------------------------------------------------------
    def _publish(self, *, tick=0, stamp=0, t=0, risk=math.inf, anomaly=True, warmup=False,
                 gates=None, triggered=(), quality="", step_us=0.0) -> None:
        from rapt.serve import idl

        s = self.stats
        s.verdicts += 1
        gates = gates or {}
        self.verdict_w.write(idl.Verdict_(
            seq=s.verdicts, state_tick=tick, state_stamp_ns=stamp, t=t, risk=float(risk),
            is_anomaly=bool(anomaly), warmup=bool(warmup), alarm_latched=self.latched,
            gate_names=list(gates), gate_risks=[float(x) for x in gates.values()],
            triggered=list(triggered), data_quality=quality, states_received=s.states_received,
            bad_messages=s.bad_messages, deadline_misses=s.deadline_misses,
            late_commands=s.late_commands, step_us=float(step_us)))
        if self.diag_w is not None:
            self._diagnostics(risk, anomaly, quality, gates)

    def _diagnostics(self, risk, anomaly, quality, gates) -> None:
        from rapt.serve import idl

        level = (3 if quality.startswith("stale") else 2 if anomaly
                 else 1 if risk >= self.cfg.warn_risk else 0)
        text = quality or ("alarm" if anomaly else "nominal")
        now = time.time_ns()
        vals = [idl.KeyValue_("risk", f"{risk:.4f}")] + [
            idl.KeyValue_(f"{k}_risk", f"{v:.4f}") for k, v in gates.items()]
        self.diag_w.write(idl.DiagnosticArray_(
            header=idl.Header_(idl.Time_(now // 10**9, now % 10**9), ""),
            status=[idl.DiagnosticStatus_(level, "rapt/monitor", text, "rapt-monitor", vals)]))

    def _flag(self, quality: str, tick: int = 0, stamp: int = 0) -> None:
        """A verdict for input that could not be scored: never nominal."""
        self._publish(tick=tick, stamp=stamp, quality=quality)
        self._record(None, None, tick, stamp, math.inf, True, quality, 0, False)

    def _record(self, obs, act, tick, stamp, risk, anomaly, quality, t, late) -> None:
        if self.cfg.record is None:
            return
        r = self._rec
        r["obs"].append(None if obs is None else obs.copy())
        r["act"].append(None if act is None else act.copy())
        for k, v in (("tick", tick), ("stamp", stamp), ("risk", risk), ("is_anomaly", anomaly),
                     ("data_quality", quality), ("t", t), ("late", late)):
            r[k].append(v)

    def _raise_alarm(self, risk: float, reason: str) -> None:
        from rapt.serve import idl

        self.latched = True
        self.stats.alarms += 1
        if self.alarm_w is not None:
            self.alarm_w.write(idl.Alarm_(True, self.stats.verdicts, float(risk), reason))
        self.log(f"ALARM (risk {risk:.3g}: {reason}); safety action: {self.cfg.safety}")

    # ---- input ------------------------------------------------------------------------
    def _on_state(self, payload: bytes, stamp: int, now: int) -> None:
        from rapt.serve import codec, dds, idl
        from rapt.serve.g1 import damping_command

        try:
            rec = codec.decode(idl.LowState_, payload)
        except ValueError as exc:
            self.stats.bad_messages += 1
            return self._flag(f"decode: {exc}", stamp=stamp)
        tick = int(rec["tick"])
        if self.cfg.check_crc and not codec.crc_ok(rec):
            self.stats.bad_messages += 1
            return self._flag(
                f"crc: LowState_ tick {tick} carries crc {int(rec['crc']):#010x}, its content gives "
                f"{codec.crc_of(rec):#010x}; the message is corrupt (if your publisher leaves crc "
                "unset, run with --no-crc-check)", tick, stamp)
        self.stats.states_received += 1
        self.last_state_ns = now
        self.latest_state = rec
        if self.damp_w is not None and self.latched:
            dds.write_raw(self.damp_w, codec.encode(idl.LowCmd_, damping_command(rec, self.cfg.damping_kd)))
            self.stats.damping_sent += 1
        if self.in_gap:
            self.monitor.reset()
            self.layout.reset()
            self.in_gap = False
            self.count = 0
        if self.every is None:  # measuring the state rate
            self.probe.append(stamp)
            span = self.probe[-1] - self.probe[0]
            if len(self.probe) <= RATE_PROBE or span < self.period_ns:
                return
            dt = span / (len(self.probe) - 1)
            self.every = self._every(1e9 / dt) if dt > 0 else 1
            self.log(f"rapt serve: rt/lowstate at {1e9 / max(dt, 1):.0f} Hz; scoring every "
                     f"{self.every} state(s)")
        self.count += 1
        if (self.count - 1) % self.every:
            return  # between monitor ticks (a state stream faster than the monitor)
        self.pending.append(_Pending(rec, stamp, now))
        if not self.layout.needs_lowcmd:
            return self._score(None, now)
        later = [(ts, c) for ts, c in self.early if ts >= stamp]  # written after this state
        self.early.clear()
        if later:
            self._answer(*later[0], now)
            self.early.extend(later[1:])

    def _on_lowcmd(self, payload: bytes, stamp: int, now: int) -> None:
        from rapt.serve import codec, idl

        try:
            rec = codec.decode(idl.LowCmd_, payload)
        except ValueError:
            self.stats.bad_messages += 1
            return
        if self.cfg.check_crc and not codec.crc_ok(rec):
            self.stats.bad_messages += 1  # the robot drops it too
            return
        self.last_cmd, self.last_cmd_ns = rec, now
        if not self._answer(stamp, rec, now):
            self.early.append((stamp, rec))

    def _answer(self, stamp: int, cmd: np.ndarray, now: int) -> bool:
        """Score the newest waiting state written at or before the command ``stamp`` with it
        (older waiting states with the previous command); False if no waiting state is that old."""
        answered = [p for p in self.pending if p.stamp_ns <= stamp]
        if not answered:
            return False
        while self.pending and self.pending[0] is not answered[-1]:
            self._score_held(now, late=True)  # older states no command answered
        if self.pending:
            self._score(cmd, now)
        return True

    def _score_held(self, now: int, late: bool) -> None:
        """Score the oldest pending tick with the previous command (none answered in time)."""
        stale_ns = self.cfg.stale_after * self.period_ns
        p = self.pending[0]
        if self.last_cmd is None or now - self.last_cmd_ns > stale_ns:
            self.pending.clear()
            since = "yet" if self.last_cmd is None else f"for {(now - self.last_cmd_ns) / 1e6:.0f} ms"
            self.stats.stale_verdicts += 1
            self.in_gap = True
            return self._flag(f"stale: no rt/lowcmd {since}; the monitor needs the policy's "
                              "commands (is the policy running on this domain?)",
                              int(p.state["tick"]), p.stamp_ns)
        self.stats.late_commands += late
        self._score(self.last_cmd, now, late=late)

    def _score(self, cmd: np.ndarray | None, now: int, late: bool = False) -> None:
        """Score the pending tick with ``cmd``; ``late``: no command answered it in time, ``cmd``
        is the previous one (recorded, so that a comparison can leave the tick out)."""
        p = self.pending.popleft()
        tick = int(p.state["tick"])
        if self.layout.needs_command and self.twist is None:
            return self._flag("stale: no rt/cmd_vel yet; this monitor needs the velocity command",
                              tick, p.stamp_ns)
        obs, act = self.layout.assemble(p.state, cmd, self.twist)
        t0 = time.perf_counter()
        v = self.monitor.step(obs, act if act.size else None)
        us = (time.perf_counter() - t0) * 1e6
        s = self.stats
        s.scored += 1
        s.step_us.append(us)
        quality = v.data_quality or ""
        self._publish(tick=tick, stamp=p.stamp_ns, t=v.t, risk=v.risk, anomaly=v.is_anomaly,
                      warmup=v.warmup, gates=v.gates, triggered=v.triggered, quality=quality,
                      step_us=us)
        self._record(obs, act, tick, p.stamp_ns, v.risk, v.is_anomaly, quality, v.t, late)
        if time.monotonic_ns() - p.recv_ns > self.period_ns:
            s.deadline_misses += 1
        if v.is_anomaly and not self.latched and self.cfg.safety != "off":
            why = quality or (", ".join(v.triggered[:4]) or max(v.gates, key=v.gates.get))
            self._raise_alarm(v.risk, why)

    # ---- loop -------------------------------------------------------------------------
    def run(self) -> ServeStats:
        from rapt.serve import dds, idl

        cfg, period = self.cfg, self.period_ns
        stale_ns = int(cfg.stale_after * period)
        wait_ns = int(cfg.command_wait * period)
        start = time.monotonic_ns()
        end = start + int(cfg.duration_s * 1e9) if cfg.duration_s else None
        self.last_state_ns = self.last_cmd_ns = start
        next_stale = start + stale_ns
        self.log(f"rapt serve: listening on domain {cfg.domain}"
                 f"{' interface ' + cfg.interface if cfg.interface else ''} for rt/lowstate"
                 f"{', rt/lowcmd' if self.cmd_r else ''}{', rt/cmd_vel' if self.twist_r else ''}; "
                 f"verdicts on rt/rapt/verdict at {1e9 / period:g} Hz; safety {cfg.safety}")
        while True:
            now = time.monotonic_ns()
            deadlines = [max(next_stale, self.last_state_ns + stale_ns)]
            if self.pending:
                deadlines.append(self.pending[0].recv_ns + wait_ns)
            if end is not None:
                deadlines.append(end)
            # at most WAKE_NS in C: Python runs a signal handler (stop()) only between calls
            self.ws.wait(min(WAKE_NS, max(0, min(deadlines) - now)))
            if self.guard.read():
                break
            now = time.monotonic_ns()
            events = [(ts, 0, d) for d, ts in dds.take_raw(self.state_r, HISTORY)]
            if self.cmd_r is not None:
                events += [(ts, 1, d) for d, ts in dds.take_raw(self.cmd_r, HISTORY)]
            if self.twist_r is not None:
                for tw in dds.take_valid(self.twist_r, 8):
                    events.append((tw.sample_info.source_timestamp, 2, tw))
            events.sort(key=lambda e: (e[0], e[1]))
            for ts, kind, data in events:
                if kind == 0:
                    self._on_state(data, ts, now)
                elif kind == 1:
                    self._on_lowcmd(data, ts, now)
                elif isinstance(data, idl.Twist_):
                    self.twist = data
            now = time.monotonic_ns()
            while self.pending and now - self.pending[0].recv_ns >= wait_ns:
                self._score_held(now, late=True)
            silence = now - self.last_state_ns
            if silence > stale_ns and now >= next_stale:
                self.stats.stale_verdicts += 1
                what = ("no rt/lowstate yet" if self.stats.states_received == 0
                        else f"no rt/lowstate for {silence / 1e6:.0f} ms")
                self._reset_stream()
                self._flag(f"stale: {what} (limit {stale_ns / 1e6:.0f} ms); is the robot or "
                           f"simulator publishing on domain {cfg.domain}"
                           f"{', interface ' + cfg.interface if cfg.interface else ''}?")
                next_stale = now + period
            if end is not None and now >= end:
                break
        self._write_record()
        return self.stats

    def _write_record(self) -> None:
        if self.cfg.record is None:
            return
        from rapt._atomic import atomic_path

        r = self._rec
        scored = [i for i, o in enumerate(r["obs"]) if o is not None]
        out = {
            "obs": np.array([r["obs"][i] for i in scored], np.float32),
            "actions": np.array([r["act"][i] for i in scored], np.float32),
            "scored": np.array(scored, np.int64),
            **{k: np.array(r[k]) for k in ("tick", "stamp", "risk", "is_anomaly", "t", "late")},
            "data_quality": np.array(r["data_quality"], dtype=str),
        }
        path = Path(self.cfg.record)
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as f:
                np.savez(f, **out)
