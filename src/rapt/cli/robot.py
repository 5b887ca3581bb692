"""Robot log commands: score, calibrate-logs, drift, monitor --replay, export-mcap, robot-mapping.

Registered on the top-level app by :func:`register`; every command imports its stack lazily, so
``rapt --help`` works without the robot extra.
"""

from __future__ import annotations

from pathlib import Path

import typer

from rapt.cli._common import console, dump_json, friendly

MAPPING_HELP = (
    "Mapping YAML from topics/fields to the named vectors, or 'g1' (built-in Unitree G1 LowState)."
)


def _write_json(path: Path, obj) -> None:
    from rapt._atomic import atomic_path

    with atomic_path(path) as tmp:
        tmp.write_text(dump_json(obj))


def score(
    checkpoint: Path = typer.Argument(..., help="Calibrated checkpoint directory."),
    log: Path = typer.Argument(..., help="MCAP file, ROS 2 bag directory (.db3/.mcap) or CSV log."),
    mapping: str | None = typer.Option(None, "--mapping", "-m", help=MAPPING_HELP),
    out: Path | None = typer.Option(None, "--out", "-o", help="Annotated MCAP to write."),
    json_out: Path | None = typer.Option(None, "--json", help="Write the summary as JSON here."),
    max_gap_ms: float | None = typer.Option(
        None, help="Silence that counts as a gap (default: 2 periods)."
    ),
    warn_risk: float = typer.Option(0.7, help="Risk from which /rapt/status says WARN."),
) -> None:
    """Score a robot log; write its verdicts back into MCAP (risk, gates, scores, DiagnosticStatus)."""
    from rapt.robot_io.score import score_log

    s = score_log(checkpoint, log, mapping, out=out, warn_risk=warn_risk, max_gap_ms=max_gap_ms)
    summ = s.summary()
    console.print(
        f"{log}: {summ['segments']} segment(s), {summ['scored_seconds']:.1f} s scored of "
        f"{summ['span_seconds']:.1f} s, {summ['gaps']} gap(s) ({summ['gap_seconds']:.2f} s); "
        f"{summ['alarm_events']} alarm event(s), {summ['anomalous_steps']} anomalous steps, "
        f"max risk {summ['max_risk']:.2f}"
    )
    for g in s.log.gaps[:5]:
        console.print(f"  gap {g.start_s:.2f}-{g.end_s:.2f} s: {', '.join(g.sources)} silent")
    if out:
        console.print(
            f"annotated MCAP written to {out} (/rapt/verdict, /rapt/status, /diagnostics)"
        )
    if json_out:
        _write_json(json_out, summ)


def calibrate_logs(
    checkpoint: Path = typer.Argument(..., help="Checkpoint directory (its gates are refitted)."),
    logs: list[Path] = typer.Argument(..., help="Verified nominal robot logs."),
    mapping: str | None = typer.Option(None, "--mapping", "-m", help=MAPPING_HELP),
    target_per_hour: float = typer.Option(1.0, help="False alarms per hour you need to show."),
    confidence: float = typer.Option(0.95, help="Confidence of the upper bound."),
    chunk_s: float = typer.Option(10.0, help="Piece length for the cross-validated alarm count."),
    k_local: float = typer.Option(5.0, help="Per-dimension margin in sigmas."),
    k_global: float = typer.Option(3.0, help="Global margin in sigmas."),
    max_gap_ms: float | None = typer.Option(None, help="Silence that counts as a gap."),
    out: Path | None = typer.Option(None, help="Write to another directory (default: in place)."),
    json_out: Path | None = typer.Option(None, "--json", help="Write the report as JSON here."),
) -> None:
    """Refit the gates on nominal real logs; report false alarms per hour with a confidence bound."""
    from rapt.calibrate import GateConfig
    from rapt.checkpoint import Checkpoint
    from rapt.robot_io.calibrate_logs import calibrate_from_logs, load_logs

    ckpt = Checkpoint.load(checkpoint)
    eps = load_logs(logs, ckpt, mapping, max_gap_ms)
    cfg = GateConfig(k_local=k_local, k_global=k_global)
    ckpt, rep = calibrate_from_logs(ckpt, eps, cfg, target_per_hour, confidence, chunk_s)
    ckpt.save(out or checkpoint)
    console.print(
        f"calibrated on {rep['minutes']:.1f} min of nominal logs ({rep['segments']} segments) "
        f"-> {out or checkpoint}"
    )
    console.print(
        f"false alarms per hour (cross-validated): {rep['false_alarms_per_hour']:.2f} "
        f"({rep['cv_false_alarms']} in {rep['minutes']:.1f} min); {confidence:.0%} upper bound "
        f"{rep['false_alarms_per_hour_upper']:.2f}"
    )
    if "warning" in rep:
        console.print(f"[yellow]warning:[/] {rep['warning']}")
    if json_out:
        _write_json(json_out, rep)


def drift(
    checkpoint: Path = typer.Argument(..., help="Calibrated checkpoint directory."),
    log: Path = typer.Argument(..., help="Robot log (MCAP, ROS 2 bag, CSV)."),
    mapping: str | None = typer.Option(None, "--mapping", "-m", help=MAPPING_HELP),
    window_s: float = typer.Option(10.0, help="Window length in seconds."),
    out: Path = typer.Option(
        Path("drift"), "--out", "-o", help="Directory for drift.json / drift.png."
    ),
) -> None:
    """Sim-to-real drift per body part over time, relative to the calibration (JSON + figure)."""
    from rapt.checkpoint import Checkpoint
    from rapt.robot_io.drift import drift_report, write_drift
    from rapt.robot_io.score import load_log

    ckpt = Checkpoint.load(checkpoint)
    rep = drift_report(ckpt, load_log(log, ckpt, mapping), window_s)
    for g, v in rep["groups"].items():
        console.print(
            f"{g:8s} mean {v['mean_relative']:+.3f}  last {v['last_relative']:+.3f}  "
            f"trend {v['trend_per_hour']:+.2f}/h{'  [yellow]drifting[/]' if v['drifting'] else ''}"
        )
    console.print(f"written: {', '.join(str(p) for p in write_drift(rep, out))}")


def monitor(
    checkpoint: Path = typer.Argument(..., help="Calibrated checkpoint directory."),
    replay: Path = typer.Option(..., "--replay", help="Robot log to replay through the monitor."),
    mapping: str | None = typer.Option(None, "--mapping", "-m", help=MAPPING_HELP),
    rerun: bool = typer.Option(
        False, "--rerun", help="Stream risk, gates and top dimensions to rerun."
    ),
    save_rrd: Path | None = typer.Option(
        None, help="With --rerun: write an .rrd file instead of spawning."
    ),
) -> None:
    """Replay a log step by step through the streaming monitor, optionally live in rerun."""
    from rapt.checkpoint import Checkpoint
    from rapt.monitor.monitor import Monitor
    from rapt.robot_io.score import load_log

    ckpt = Checkpoint.load(checkpoint)
    res = load_log(replay, ckpt, mapping)
    mon = Monitor.from_checkpoint(checkpoint)
    view = None
    if rerun:
        from rapt.robot_io.rerun_view import RerunView

        view = RerunView(ckpt.dim_names, save=save_rrd)
    eps, alarms = res.episodes, 0
    for i, obs in enumerate(eps.obs):
        mon.reset()
        prev = False
        for t in range(obs.shape[0]):
            v = mon.step(obs[t], None if eps.actions is None else eps.actions[i][t])
            if view is not None:
                view.log(v, int(res.tick_ns[i][t]))
            if v.is_anomaly and not prev:
                alarms += 1
                console.print(
                    f"segment {i} t={t * eps.dt:.2f} s: alarm, risk {v.risk:.2f} ({v.gate}) "
                    f"{', '.join(v.triggered[:5])}"
                )
            prev = v.is_anomaly
    console.print(f"{alarms} alarm event(s) in {eps.n_steps * eps.dt:.1f} s")
    if view is not None:
        view.close()


def export_mcap(
    episodes: Path = typer.Argument(..., help="G1 simulator episodes (.npz etc.)."),
    out: Path = typer.Argument(..., help="MCAP file to write."),
    select: str | None = typer.Option(None, "--episodes", help="Comma-separated episode indices."),
) -> None:
    """Export G1 episodes as an MCAP with unitree_hg LowState, /cmd_vel and /policy/action."""
    from rapt.data import Episodes
    from rapt.robot_io.unitree import export_lowstate_mcap

    eps = Episodes.load(episodes)
    if select:
        eps = eps.select([int(x) for x in select.split(",")])
    export_lowstate_mcap(eps, out)
    console.print(f"{len(eps)} episode(s), {eps.n_steps} steps -> {out}")


def robot_mapping(
    out: Path = typer.Argument(..., help="YAML file to write."),
    no_command: bool = typer.Option(False, help="Without the velocity command (dance task)."),
) -> None:
    """Write the built-in Unitree G1 LowState mapping as YAML, to start your own."""
    import yaml

    from rapt.robot_io.unitree import g1_mapping_dict

    out.write_text(
        yaml.safe_dump(
            g1_mapping_dict(not no_command), sort_keys=False, default_flow_style=None, width=100
        )
    )
    console.print(f"G1 mapping written to {out}")


def register(app: typer.Typer) -> None:
    """Add the robot-log commands to ``app``."""
    app.command("score")(friendly(score))
    app.command("calibrate-logs")(friendly(calibrate_logs))
    app.command("drift")(friendly(drift))
    app.command("monitor")(friendly(monitor))
    app.command("export-mcap")(friendly(export_mcap))
    app.command("robot-mapping")(friendly(robot_mapping))
