"""``rapt serve CHECKPOINT --dds``: the monitor live on the robot's DDS bus (see docs/robot_io.md).

Added to the top level by :mod:`rapt.cli.main`; cyclonedds is imported only when the command
runs, so ``rapt --help`` works without the dds extra.
"""

from __future__ import annotations

import json
import signal
from pathlib import Path

import typer

from rapt.cli._common import Commands, console

commands = Commands()


@commands.command("serve")
def serve(
    checkpoint: Path = typer.Argument(..., help="Calibrated checkpoint directory (or exported .onnx)."),
    dds: bool = typer.Option(False, "--dds", help="Listen on Unitree SDK 2 DDS (rt/lowstate, rt/lowcmd)."),
    domain: int = typer.Option(0, help="DDS domain id (the G1 uses 0)."),
    interface: str | None = typer.Option(
        None, help="Network interface: lo (this machine only) or the robot's, e.g. eth0. "
        "Default: Cyclone DDS's choice, or CYCLONEDDS_URI when set."),
    mapping: str = typer.Option("g1", "--mapping", "-m", help="g1 (velocity task), g1-dance "
                                "(no command), or a robot_io mapping YAML over /lowstate, "
                                "/cmd_vel, /policy/action."),
    action_scale: float = typer.Option(0.25, help="LowCmd_ target q = q0 + scale * raw action."),
    safety: str = typer.Option("off", help="On the first alarm: off | flag (publish "
                               "rt/rapt/alarm) | damp (also publish damping LowCmd_; read the "
                               "risks in docs/robot_io.md first)."),
    damping_kd: float = typer.Option(3.0, help="Joint damping of the damping command (N m s/rad)."),
    diagnostics: bool = typer.Option(False, help="Also publish rt/diagnostics (ROS 2 /diagnostics)."),
    crc_check: bool = typer.Option(True, "--crc-check/--no-crc-check",
                                   help="Flag LowState_ and drop LowCmd_ with a wrong CRC."),
    state_hz: float = typer.Option(500.0, help="Rate of rt/lowstate (a G1 publishes at 500 Hz); "
                                   "0: measure it at the start of each segment."),
    stale_after: float = typer.Option(1.5, help="Monitor periods of silence before a stale verdict."),
    command_wait: float = typer.Option(0.5, help="Monitor periods a tick waits for its LowCmd_."),
    duration: float | None = typer.Option(None, help="Stop after this many seconds."),
    record: Path | None = typer.Option(None, help="Write what was scored to this .npz on exit."),
) -> None:
    """Serve a monitor on the robot's bus: verdicts on rt/rapt/verdict, watchdog, safety action."""
    from rapt.errors import ConfigError

    if not dds:
        raise ConfigError("rapt serve needs a transport: add --dds (Unitree SDK 2 DDS)")
    from rapt.serve.server import ServeConfig, Server

    cfg = ServeConfig(domain=domain, interface=interface, mapping=mapping,
                      action_scale=action_scale, state_hz=state_hz or None, stale_after=stale_after,
                      command_wait=command_wait, check_crc=crc_check,
                      safety=safety, damping_kd=damping_kd, diagnostics=diagnostics,
                      duration_s=duration, record=record)
    server = Server(checkpoint, cfg, log=lambda m: console.print(m, highlight=False))
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: server.stop())
    stats = server.run()
    console.print("rapt serve: stopped; " + json.dumps(stats.summary()), highlight=False)


def sim_serve(
    monitor: Path | None = typer.Option(None, help="Also run 'rapt serve' with this checkpoint."),
    seconds: float = typer.Option(10.0, help="Episode length (s) unless the robot falls."),
    seed: int = typer.Option(0, help="Episode seed (command, nominal variation, fault)."),
    fault: str = typer.Option("none", help="A fault to inject (rapt sim collect's names)."),
    onset_s: float | None = typer.Option(None, help="Fault onset (s); default: random."),
    severity: float | None = typer.Option(None, help="Fault severity in [0, 1]; default: random."),
    domain: int = typer.Option(0, help="DDS domain id."),
    interface: str = typer.Option("lo", help="Network interface (lo keeps it on this machine)."),
    record: Path | None = typer.Option(None, help="Write the simulator's episode (.npz)."),
    serve_record: Path | None = typer.Option(None, help="Pass --record to rapt serve."),
    safety: str = typer.Option("off", help="Pass --safety to rapt serve (off, flag, damp)."),
    randomize: bool = typer.Option(True, help="Nominal domain randomisation and sensor noise."),
    lockstep: bool = typer.Option(False, help="Step on each command's receipt, however long the "
                                  "policy takes (reproducible under load), instead of real time."),
) -> None:
    """The MuJoCo G1 on a DDS bus, its policy as a separate process, optionally rapt serve."""
    from rapt.sim.dds_bridge import SimBusConfig, serve_sim

    cfg = SimBusConfig(seconds=seconds, seed=seed, fault=fault, onset_s=onset_s,
                       severity=severity, domain=domain, interface=interface,
                       randomize=randomize, record=record, lockstep=lockstep)
    extra = ["--safety", safety] + (["--record", str(serve_record)] if serve_record else [])
    out = serve_sim(cfg, monitor, extra, log=lambda m: console.print(m, highlight=False))
    kids = out.pop("children")
    console.print("rapt sim serve: " + json.dumps(out), highlight=False)
    for name, (rc, tail) in kids.items():
        last = [ln for ln in tail.splitlines() if ln.strip()][-3:]
        console.print(f"  {name} (exit {rc}): " + " | ".join(last), highlight=False)
