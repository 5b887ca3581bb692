"""``rapt sim serve``: the MuJoCo G1 as a robot on a DDS bus, its policy as a separate process.

Three processes talk only through Cyclone DDS, as on a G1 with Unitree SDK 2::

    simulator (this process)                      policy node (child)          rapt serve (child)
    publishes rt/cmd_vel, rt/lowstate  ------->   reads state + command   ---> listens to all three
    applies the latest rt/lowcmd       <-------   publishes rt/lowcmd          publishes rt/rapt/verdict

- The simulator is :class:`rapt.sim.rollout.Simulator` with a per-step hook: it publishes what the
  sensors report (after any injected fault), then waits for the next LowCmd_ on the bus and
  applies it (the in-process policy's own action is discarded). A damping LowCmd_ (kp 0) sets the
  PD gains to it, as the motor drivers would. It runs in real time (50 Hz) and waits for the
  command (at most ``command_timeout_s`` per step, then the previous command is held). With
  ``lockstep`` it waits for every command however long the policy takes (up to
  ``start_timeout_s``), and the served monitor waits as long: each state is then paired with the
  command that answered it, whatever the machine's load (tests, reproducible recordings).
- The LowState_ IMU quaternion carries the sensed tilt with zero yaw (the policy and the monitor
  use only projected gravity); ``tick`` is the simulation time in ms; the CRC is filled.
- The policy node runs the same pretrained ONNX policy from LowState_ and Twist_ alone; on
  ``rt/rapt/alarm`` it stops commanding (the hand-over a ``--safety damp`` setup needs).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rapt.serve.g1 import lowcmd_from_targets, lowstate_from_obs, twist_from_command

CONTROL_HZ = 50


@dataclass
class SimBusConfig:
    seconds: float = 10.0
    seed: int = 0
    fault: str = "none"
    onset_s: float | None = None
    severity: float | None = None
    domain: int = 0
    interface: str | None = "lo"
    readers: int = 1
    """LowState_ readers to wait for before starting (the policy node, plus rapt serve)."""
    start_timeout_s: float = 60.0
    command_timeout_s: float = 0.2
    """Real time: how long a step waits for its LowCmd_ before holding the previous one."""
    lockstep: bool = False
    """Step strictly on command receipt: wait for each LowCmd_ (up to ``start_timeout_s``)."""
    randomize: bool = True
    record: Path | None = None


def run_sim(cfg: SimBusConfig, log=print) -> dict:
    """Run one G1 episode on the bus; returns a summary (and writes ``cfg.record``)."""
    from cyclonedds.core import WaitSet

    from rapt.serve import codec, dds, idl
    from rapt.serve.g1 import LOCO_ACTION_SCALE, action_from_targets, is_damping
    from rapt.sim.randomize import NO_RANDOMIZATION
    from rapt.sim.rollout import HookResponse, Simulator
    from rapt.sim.sensors import monitor_names

    bus = dds.Bus(cfg.domain, cfg.interface)
    state_w = bus.writer("rt/lowstate", idl.LowState_, depth=8)
    twist_w = bus.writer("rt/cmd_vel", idl.Twist_, depth=8)
    cmd_r = bus.reader("rt/lowcmd", idl.LowCmd_, reliable=True, depth=16)
    ws = WaitSet(bus.participant)
    ws.attach(dds.condition(cmd_r))
    sim = Simulator("velocity", "ppo")
    col = {n: i for i, n in enumerate(monitor_names("velocity"))}
    t0 = time.monotonic()
    while dds.matched(state_w) < cfg.readers:
        if time.monotonic() - t0 > cfg.start_timeout_s:
            raise TimeoutError(
                f"only {dds.matched(state_w)} of {cfg.readers} rt/lowstate readers after "
                f"{cfg.start_timeout_s:.0f} s; is the policy node running on domain {cfg.domain}?")
        time.sleep(0.01)
    log(f"rapt sim serve: {cfg.readers} reader(s) matched; running {cfg.seconds:g} s, fault {cfg.fault}")
    wait_s = cfg.start_timeout_s if cfg.lockstep else cfg.command_timeout_s
    st = {"held": 0, "silent": 0.0, "damping_steps": 0, "start": None, "last": None, "gains": None}

    def hook(info):
        if st["start"] is None:
            st["start"] = time.monotonic()
            st["gains"] = (sim.kp.copy(), sim.kd.copy())
        delay = st["start"] + info.t / CONTROL_HZ - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        dds.take_raw(cmd_r)  # anything older than this state answers an earlier one
        twist_w.write(twist_from_command(info.obs[[col["cmd_vx"], col["cmd_vy"], col["cmd_yaw"]]]))
        dds.write_raw(state_w, codec.encode(idl.LowState_, lowstate_from_obs(info.obs, col, info.t * 20)))
        deadline = time.monotonic() + wait_s
        got = None
        while got is None and time.monotonic() < deadline:
            ws.wait(int((deadline - time.monotonic()) * 1e9))
            for data, _ in dds.take_raw(cmd_r):
                rec = codec.decode(idl.LowCmd_, data)
                if codec.crc_ok(rec):
                    got = rec
        if got is None:
            st["held"] += 1
            st["silent"] += wait_s
            if st["last"] is None or st["silent"] > 1.0 or cfg.lockstep:
                log(f"rapt sim serve: no rt/lowcmd for {st['silent']:.1f} s; stopping")
                return HookResponse(stop=True)
            got = st["last"]
        else:
            st["silent"] = 0.0
        st["last"] = got
        mc = got["motor_cmd"]
        if is_damping(got):
            st["damping_steps"] += 1
            sim.kp[:] = mc["kp"][:29]
            sim.kd[:] = mc["kd"][:29]
        else:
            sim.kp[:], sim.kd[:] = st["gains"]
        return action_from_targets(mc["q"], LOCO_ACTION_SCALE)

    onset = None if cfg.onset_s is None else int(round(cfg.onset_s * CONTROL_HZ))
    rec = sim.run(cfg.seed, cfg.seconds, fault=cfg.fault, on_step=hook, onset=onset,
                  severity=cfg.severity, randomization=None if cfg.randomize else NO_RANDOMIZATION)
    summary = {"steps": int(rec.obs.shape[0]), "fault": rec.fault, "onset": int(rec.onset),
               "fall_step": int(rec.fall_step), "held_commands": st["held"],
               "damping_steps": st["damping_steps"]}
    if cfg.record is not None:
        Path(cfg.record).parent.mkdir(parents=True, exist_ok=True)
        np.savez(cfg.record, obs=rec.obs, actions=rec.actions, step_labels=rec.step_labels,
                 ticks=np.arange(rec.obs.shape[0]) * 20, **{k: v for k, v in summary.items()
                                                          if k in ("onset", "fall_step", "held_commands")})
    return summary


def run_policy_node(domain: int, interface: str | None, idle_exit_s: float = 3.0,
                    obey_alarm: bool = True) -> int:
    """The pretrained G1 velocity policy as a DDS node; returns the number of commands sent."""
    from cyclonedds.core import WaitSet

    from rapt.serve import codec, dds, idl
    from rapt.sim.policies import load_policy
    from rapt.sim.scene import build_g1
    from rapt.sim.sensors import Reading

    pol = load_policy("velocity", "ppo", build_g1())
    pol.act(np.zeros((1, pol.obs_dim), np.float32))  # the first ONNX run is slow: not on the bus
    bus = dds.Bus(domain, interface)
    state_r = bus.reader("rt/lowstate", idl.LowState_, reliable=True, depth=8)
    twist_r = bus.reader("rt/cmd_vel", idl.Twist_, reliable=True, depth=8)
    alarm_r = bus.reader("rt/rapt/alarm", idl.Alarm_, reliable=True, depth=1)
    cmd_w = bus.writer("rt/lowcmd", idl.LowCmd_, depth=8)
    ws = WaitSet(bus.participant)
    ws.attach(dds.condition(state_r))
    last, sent, stopped = np.zeros(29), 0, False
    seen = None  # the idle timer starts with the first state
    while seen is None or time.monotonic() - seen < idle_exit_s:
        ws.wait(int(0.1e9))
        for tw in dds.take_valid(twist_r, 8):
            pol.command = np.array([tw.linear.x, tw.linear.y, tw.angular.z])
        if obey_alarm and not stopped and any(a.raised for a in dds.take_valid(alarm_r, 4)):
            stopped = True  # hand the robot over to the safety action
        for data, _ in dds.take_raw(state_r):
            seen = time.monotonic()
            s = codec.decode(idl.LowState_, data)
            if not codec.crc_ok(s):
                continue
            ms, imu = s["motor_state"], s["imu_state"]
            r = Reading(imu["quaternion"].astype(float), imu["gyroscope"].astype(float),
                        ms["q"][:29].astype(float), ms["dq"][:29].astype(float))
            action = pol.act(pol.observe(r, last))
            last = action
            if stopped:
                continue
            cmd = lowcmd_from_targets(pol.target(action), pol.kp, pol.kd, int(s["mode_machine"]))
            dds.write_raw(cmd_w, codec.encode(idl.LowCmd_, cmd))
            sent += 1
    return sent


def _child(args: list[str], env: dict | None = None) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, *args], env=env or dict(os.environ),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def serve_sim(cfg: SimBusConfig, monitor: Path | None = None, serve_args: list[str] = (),
              log=print) -> dict:
    """Start the policy node (and ``rapt serve`` when ``monitor`` is given), run, stop them."""
    bus_args = ["--domain", str(cfg.domain)] + (["--interface", cfg.interface] if cfg.interface else [])
    kids = {"policy": _child(["-m", "rapt.sim.dds_bridge", "policy", *bus_args])}
    # the simulator waits for the policy's command (up to command_timeout_s, or as long as it
    # takes in lockstep): let the served monitor wait as long for it, so that it pairs each state
    # with the applied command, and not call the stream stale while the simulator waits
    wait_s = cfg.start_timeout_s if cfg.lockstep else cfg.command_timeout_s
    wait = wait_s * CONTROL_HZ
    stale = ["--stale-after", str(wait + 1)] if cfg.lockstep else []
    if monitor is not None:
        kids["serve"] = _child(["-m", "rapt.cli.main", "serve", str(monitor), "--dds", *bus_args,
                                "--state-hz", str(CONTROL_HZ), "--command-wait", str(wait),
                                *stale, *serve_args])
    cfg = SimBusConfig(**{**vars(cfg), "readers": 1 + (monitor is not None)})
    try:
        summary = run_sim(cfg, log=log)
    finally:
        time.sleep(0.3)  # let the last verdicts out
        outputs = {}
        for name, p in kids.items():
            p.terminate()
            try:
                outputs[name] = p.communicate(timeout=20)[0]
            except subprocess.TimeoutExpired:
                p.kill()
                outputs[name] = p.communicate()[0]
    summary["children"] = {k: (p.returncode, outputs[k][-2000:]) for k, p in kids.items()}
    return summary


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rapt.sim.dds_bridge")
    ap.add_argument("role", choices=["policy"])
    ap.add_argument("--domain", type=int, default=0)
    ap.add_argument("--interface", default=None)
    ap.add_argument("--idle-exit-s", type=float, default=3.0)
    a = ap.parse_args(argv)
    import signal

    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    n = run_policy_node(a.domain, a.interface, a.idle_exit_s)
    print(f"policy node: {n} commands sent", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
