"""Robot log commands: score, drift, monitor --replay, export-mcap, robot-mapping.

``rapt train LOG... --mapping M`` and ``rapt calibrate`` on logs use the helpers here.

Every command imports its stack lazily, so
``rapt --help`` works without the robot extra.
"""

from __future__ import annotations

from pathlib import Path

import typer

from rapt._text import duration
from rapt.cli._common import Commands, console, dump_json

commands = Commands()
"""The robot-log commands, added to the top level by :mod:`rapt.cli.main`."""

MAPPING_HELP = (
    "Mapping YAML from topics/fields to the named vectors, or 'g1' (built-in Unitree G1 LowState)."
)


def _write_json(path: Path, obj) -> None:
    from rapt._atomic import atomic_path

    with atomic_path(path) as tmp:
        tmp.write_text(dump_json(obj))


START_HELP = "Seconds from the log start (the first message on any mapped topic)."
STALENESS_HELP = ("Alarm on a channel frozen longer than in any nominal calibration data, or a "
                  "timestamp that does not advance (default: on where the calibration measured "
                  "it).")
MAX_GAPS_SHOWN = 10


def resampling_note(res) -> str | None:
    """One line on the sources whose repeats or unused messages exceed what the rates imply.

    Resampling a 500 Hz log to a 50 Hz monitor leaves 90 % of its messages unused, and a 30 Hz
    IMU repeats 40 % of 50 Hz ticks: that is the rate the monitor was asked to run at, and says
    nothing. Jitter or bursts beyond that (more than 1 % of ticks or messages) are named.
    """
    rate = 1.0 / res.episodes.dt
    parts = []
    for where, u in res.sources.items():
        src = max(u["rate_hz"], 1e-9)
        dup = u["duplicated_fraction"] - max(0.0, 1.0 - src / rate)
        drop = u["dropped_fraction"] - max(0.0, 1.0 - rate / src)
        if dup > 0.01 or drop > 0.01:
            entry = where.rsplit(": ", 1)[-1]
            parts.append(
                f"{u['topic']} ({entry}, {src:.1f} Hz) {u['duplicated_fraction']:.0%} of ticks "
                f"repeat a message, {u['dropped_fraction']:.0%} of messages unused"
            )
    if not parts:
        return None
    return (
        f"resampling to {rate:g} Hz: more repeats or unused messages than the rates explain "
        f"(jitter or bursts): {'; '.join(parts[:3])}"
        + (f"; and {len(parts) - 3} more source(s) (all in --json)" if len(parts) > 3 else "")
    )


def print_log_report(res, console=console) -> None:
    """The clock, the gaps (the first few and how many more) and resampling beyond the rates."""
    from rich.markup import escape  # column and topic names are text, not markup ('time [s]')

    clocks = res.clocks
    n_gaps = f"{len(res.gaps)} gap(s)"
    if clocks and all(c.startswith("column ") for c in clocks.values()):  # a CSV log
        console.print(f"time: {escape(next(iter(clocks.values())))}; {n_gaps}")
    else:
        line = f"clock: {', '.join(f'{t} {c}' for t, c in clocks.items())}; {n_gaps} on this clock"
        if any(c != "log" for c in clocks.values()):
            line += " (try 'clock: log' in the mapping to compare)"
        elif any(getattr(res, "stamped", {}).values()):  # 'clock: log' chosen over header stamps
            line += " (try 'clock: header', the sensors' stamps, in the mapping to compare)"
        console.print(escape(line))
    for g in res.gaps[:MAX_GAPS_SHOWN]:
        console.print(
            escape(f"  gap {g.start_s:.2f}-{g.end_s:.2f} s: {', '.join(g.sources)} silent")
        )
    if len(res.gaps) > MAX_GAPS_SHOWN:
        console.print(f"  ... and {len(res.gaps) - MAX_GAPS_SHOWN} more gap(s) (all in --json)")
    if res.unscored_tail_s > 0.5 and res.ended_first:
        console.print(
            f"  last {res.unscored_tail_s:.2f} s not scored: {res.ended_first} ended first "
            "(end of log, not a gap)"
        )
    note = resampling_note(res)
    if note:
        console.print(f"  {escape(note)}")


@commands.command("score")
def score(
    checkpoint: Path = typer.Argument(..., help="Calibrated checkpoint directory."),
    log: Path = typer.Argument(..., help="MCAP, ROS 2 bag (.db3/dir), ROS 1 .bag or CSV log."),
    mapping: str | None = typer.Option(None, "--mapping", "-m", help=MAPPING_HELP),
    out: Path | None = typer.Option(None, "--out", "-o", help="Annotated MCAP to write."),
    json_out: Path | None = typer.Option(None, "--json", help="Write the summary as JSON here."),
    max_gap_ms: float | None = typer.Option(
        None, help="Silence that counts as a gap (default: 2 periods)."
    ),
    warn_risk: float = typer.Option(0.7, help="Risk from which /rapt/status says WARN."),
    start: float | None = typer.Option(None, help=START_HELP),
    end: float | None = typer.Option(None, help=START_HELP),
    staleness: bool | None = typer.Option(None, "--staleness/--no-staleness", help=STALENESS_HELP),
) -> None:
    """Score a robot log; write its verdicts back into MCAP (risk, gates, scores, DiagnosticStatus)."""
    from rapt.robot_io.score import score_log

    s = score_log(
        checkpoint, log, mapping, out=out, warn_risk=warn_risk, max_gap_ms=max_gap_ms,
        start_s=start, end_s=end, check_staleness=staleness,
    )  # fmt: skip
    summ = s.summary()
    console.print(
        f"{log}: {summ['segments']} segment(s), {summ['scored_seconds']:.1f} s scored of "
        f"{summ['span_seconds']:.1f} s from {summ['first_tick_s']:.2f} s, {summ['gaps']} gap(s) "
        f"({summ['gap_seconds']:.2f} s); {summ['alarm_events']} alarm event(s), "
        f"{summ['anomalous_steps']} anomalous steps ({summ['anomalous_fraction']:.1%}), "
        f"max risk {summ['max_risk']:.2f}"
    )
    print_log_report(s.log)
    if summ["events"]:
        by_gate = [
            f"{g} {v['share_of_anomalous_steps']:.0%} ({v['events']} event(s))"
            for g, v in sorted(summ["gates"].items(), key=lambda kv: -kv[1]["anomalous_steps"])
            if v["anomalous_steps"]
        ]
        console.print(f"anomalous steps by deciding gate: {', '.join(by_gate)}")
    for e in summ["events"][:MAX_EVENTS_SHOWN]:
        console.print(f"  {event_line(e)}")
    if len(summ["events"]) > MAX_EVENTS_SHOWN:
        console.print(
            f"  ... and {len(summ['events']) - MAX_EVENTS_SHOWN} more alarm event(s)"
            + (" (all in --json)" if json_out else " (all with --json)")
        )
    if out:
        console.print(
            f"annotated MCAP written to {out} (/rapt/verdict, /rapt/status, /diagnostics)"
        )
    if json_out:
        _write_json(json_out, summ)


MAX_EVENTS_SHOWN = 5


def event_line(e: dict, clock_ns: int | None = None) -> str:
    """One alarm event: where it starts, how long it lasts, its peak risk and what fired."""
    when = f" (log clock {clock_ns / 1e9:.3f})" if clock_ns is not None else ""
    fired = f" {', '.join(e['triggered'][:5])}" if e["triggered"] else ""
    peak = ("unscorable input" if e["peak_risk"] is None
            else f"peak risk {e['peak_risk']:.2f}")  # fmt: skip
    quality = f"; {e['data_quality']}" if e.get("data_quality") else ""
    return (
        f"alarm at {e['start_s']:.2f} s{when} for {duration(e['duration_s'])}: {peak} "
        f"at {e['peak_s']:.2f} s ({e['gate']}){fired}{quality}"
    )


@commands.command("drift")
def drift(
    checkpoint: Path = typer.Argument(..., help="Calibrated checkpoint directory."),
    log: Path = typer.Argument(..., help="Robot log (MCAP, ROS 1/2 bag, CSV)."),
    mapping: str | None = typer.Option(None, "--mapping", "-m", help=MAPPING_HELP),
    window_s: float = typer.Option(10.0, help="Window length in seconds."),
    out: Path = typer.Option(
        Path("drift"), "--out", "-o", help="Directory for drift.json / drift.png."
    ),
    start: float | None = typer.Option(None, help=START_HELP),
    end: float | None = typer.Option(None, help=START_HELP),
) -> None:
    """Sim-to-real drift per body part over time, relative to the calibration (JSON + figure)."""
    from rapt.checkpoint import Checkpoint
    from rapt.robot_io.drift import drift_report, write_drift
    from rapt.robot_io.score import load_log

    ckpt = Checkpoint.load(checkpoint)
    rep = drift_report(ckpt, load_log(log, ckpt, mapping, start_s=start, end_s=end), window_s)
    where = (
        f" between {rep['first_s']:.2f} and {rep['last_s']:.2f} s" if rep["scored_steps"] else ""
    )
    console.print(
        f"{duration(rep['scored_s'])} scored ({rep['scored_steps']} steps{where}; gaps and "
        f"warm-up left out): {rep['anomalous_fraction']:.1%} anomalous (all gates), "
        f"{rep['out_of_range_fraction']:.1%} outside the range gate"
    )
    for g, v in rep["groups"].items():
        trend = "n/a" if v["trend_per_hour"] is None else f"{v['trend_per_hour']:+.2f}/h"
        console.print(
            f"{g:14s} mean {v['mean_relative']:+.3f}  last {v['last_relative']:+.3f}  "
            f"out of range {v['out_of_range']:.1%}  trend {trend}"
            f"{'  [yellow]drifting[/]' if v['drifting'] else ''}"
        )
    if rep.get("trend_note"):
        console.print(rep["trend_note"])
    console.print(
        f"drifting: {', '.join(rep['drifting_groups']) or 'nothing'}; written: "
        f"{', '.join(str(p) for p in write_drift(rep, out))}"
    )


@commands.command("monitor")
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
    start: float | None = typer.Option(None, help=START_HELP),
    end: float | None = typer.Option(None, help=START_HELP),
    staleness: bool | None = typer.Option(None, "--staleness/--no-staleness", help=STALENESS_HELP),
    max_events: int = typer.Option(20, help="Print at most this many alarm events."),
) -> None:
    """Replay a log step by step through the streaming monitor, optionally live in rerun.

    Times are seconds from the log start (the same as --start/--end and the gap report) with the
    log's own clock time in brackets.
    """
    from rapt.checkpoint import Checkpoint
    from rapt.monitor.monitor import Monitor
    from rapt.robot_io.score import load_log

    ckpt = Checkpoint.load(checkpoint)
    res = load_log(replay, ckpt, mapping, start_s=start, end_s=end)
    mon = Monitor.from_checkpoint(checkpoint, check_staleness=staleness)
    view = None
    if rerun:
        from rapt.robot_io.rerun_view import RerunView

        view = RerunView(ckpt.dim_names, save=save_rrd)
    from rapt.robot_io.score import EventTracker

    eps, alarms, anomalous, start_tick = res.episodes, 0, 0, 0

    def report(ev) -> None:
        nonlocal alarms
        if ev is None:
            return
        alarms += 1
        if alarms <= max_events:
            console.print(event_line(ev.to_dict(), start_tick))

    for i, obs in enumerate(eps.obs):
        mon.reset()
        tracker = EventTracker(eps.dt)
        for t in range(obs.shape[0]):
            tick = int(res.tick_ns[i][t])
            act = None if eps.actions is None else eps.actions[i][t]
            now = float(res.seconds(tick))
            v = mon.step(obs[t], act, timestamp=now)
            if view is not None:
                view.log(v, tick)
            anomalous += bool(v.is_anomaly)
            if v.is_anomaly and not tracker.is_open:
                start_tick = tick
            report(tracker.step(v, now))
        report(tracker.close())
    if alarms > max_events:
        console.print(f"... and {alarms - max_events} more alarm event(s)")
    n = eps.n_steps
    console.print(
        f"{alarms} alarm event(s), {anomalous} of {n} steps anomalous ({anomalous / max(n, 1):.1%}) "
        f"in {n * eps.dt:.1f} s scored ({len(eps)} segment(s), from "
        f"{res.seconds(res.t0_ns):.2f} s)"
    )
    if view is not None:
        view.close()


def episodes_for_training(data: list[Path], mapping, chunk_s, start, end):
    """Nominal episodes for 'rapt train', and the channel schema when they come from logs."""
    from rapt.data import Episodes
    from rapt.errors import ConfigError
    from rapt.robot_io.train_logs import episodes_from_logs, is_log

    logs = [d for d in data if is_log(d)]
    if logs or mapping is not None:
        if len(logs) != len(data):
            others = [str(d) for d in data if not is_log(d)]
            raise ConfigError(
                f"{others[:3]} are not robot logs (.mcap, .bag, .db3 / bag directory, .csv); "
                "train on logs or on one episode file, not both"
            )
        got = episodes_from_logs(logs, mapping, 10.0 if chunk_s is None else chunk_s, start, end)
        for r in got.logs:
            console.print(
                f"{r.episodes.source}: {r.episodes.n_steps * r.episodes.dt:.1f} s in "
                f"{len(r.episodes)} segment(s) from {r.seconds(r.t0_ns):.2f} s"
            )
            print_log_report(r)
        schema = got.mapping.channel_schema(got.episodes.dim_names)
        return got.episodes, schema
    if len(data) != 1:
        raise ConfigError(
            f"{len(data)} episode files given; give one (or robot logs with --mapping)"
        )
    if start is not None or end is not None or chunk_s is not None:
        raise ConfigError(
            "--start, --end and --chunk-s apply to robot logs; episode files are already episodes"
        )
    return Episodes.load(data[0]).nominal(), None


def report_log_calibration(ckpt, split) -> dict:
    """After 'rapt train' on logs: say, with the numbers, when its own calibration is too short."""
    from rapt.robot_io.train_logs import calibration_check

    chk = calibration_check(ckpt, split)
    if "warning" in chk:
        tag = "[bold red]WARNING:[/]" if chk["loud"] else "[yellow]warning:[/]"
        console.print(f"{tag} {chk['warning']}", highlight=False)
    return chk


@commands.command("export-mcap")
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


@commands.command("robot-mapping")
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
