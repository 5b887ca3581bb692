"""Robot log commands: score, calibrate-logs, drift, monitor --replay, export-mcap, robot-mapping.

``rapt train LOG... --mapping M`` and ``rapt calibrate --from-logs`` use the helpers here.

Registered on the top-level app by :func:`register`; every command imports its stack lazily, so
``rapt --help`` works without the robot extra.
"""

from __future__ import annotations

from pathlib import Path

import typer

from rapt._text import duration
from rapt.cli._common import console, dump_json, friendly

MAPPING_HELP = (
    "Mapping YAML from topics/fields to the named vectors, or 'g1' (built-in Unitree G1 LowState)."
)


def _write_json(path: Path, obj) -> None:
    from rapt._atomic import atomic_path

    with atomic_path(path) as tmp:
        tmp.write_text(dump_json(obj))


START_HELP = "Seconds from the log start (the first message on any mapped topic)."
STALENESS_HELP = "Also alarm on a channel frozen longer than in any nominal calibration data."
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
    staleness: bool = typer.Option(False, help=STALENESS_HELP),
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
    return (
        f"alarm at {e['start_s']:.2f} s{when} for {duration(e['duration_s'])}: {peak} "
        f"at {e['peak_s']:.2f} s ({e['gate']}){fired}"
    )


def _persistence(text: str) -> tuple[int, int]:
    from rapt.errors import ConfigError

    try:
        k, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise ConfigError(f"--persistence {text!r}; write K/N, e.g. 3/5 (1/1 is off)") from None
    return k, n


def recalibration_config(ckpt, **given):
    """The checkpoint's gate configuration with only the options given (not None) replaced;
    ``persistence`` is the command line's "K/N"."""
    from rapt.robot_io.calibrate_logs import recalibration_config as keep_existing

    text = given.pop("persistence", None)
    if text is not None:
        given["persistence_k"], given["persistence_n"] = _persistence(text)
    return keep_existing(ckpt, **given)


def describe_gates(cfg) -> str:
    """The gate settings a user can choose, in one line."""
    from dataclasses import asdict

    c = asdict(cfg)
    onoff = lambda k: "on" if c[k] else "off"  # noqa: E731
    parts = [f"mode {c['mode']}"]
    if c["mode"] == "per_hour" and "target_per_hour" in c:
        parts.append(f"target {c['target_per_hour']:g}/h")
    parts += [
        f"k_local {c['k_local']:g}",
        f"k_global {c['k_global']:g}",
        f"range {onoff('use_range')}",
    ]
    if "use_cusum" in c and c["mode"] == "per_hour":
        parts.append(f"cusum {onoff('use_cusum')}")
    parts += [
        f"warmup {c['warmup_steps']}",
        f"persistence {c['persistence_k']}/{c['persistence_n']}",
        f"latch {onoff('latch')}",
    ]
    return ", ".join(parts)


def run_calibrate_logs(
    checkpoint: Path,
    logs: list[Path],
    mapping: str | None,
    cfg,
    target_per_hour: float | None = None,
    confidence: float = 0.95,
    chunk_s: float = 10.0,
    max_gap_ms: float | None = None,
    out: Path | None = None,
    json_out: Path | None = None,
    start: float | None = None,
    end: float | None = None,
    kept: str | None = None,
) -> dict:
    """Refit ``checkpoint``'s gates with ``cfg`` on nominal logs; print and return the report."""
    from rapt.checkpoint import Checkpoint
    from rapt.robot_io.calibrate_logs import calibrate_from_logs, load_logs

    ckpt = Checkpoint.load(checkpoint)
    eps = load_logs(logs, ckpt, mapping, max_gap_ms, start, end)
    if target_per_hour is None:
        target_per_hour = getattr(cfg, "target_per_hour", None) or 1.0
    ckpt, rep = calibrate_from_logs(ckpt, eps, cfg, target_per_hour, confidence, chunk_s)
    ckpt.save(out or checkpoint)
    length = duration(rep["minutes"] * 60)
    console.print(
        f"calibrated on {length} of nominal logs ({rep['segments']} segment(s)) "
        f"-> {out or checkpoint}"
    )
    console.print(f"gates: {describe_gates(cfg)}" + (f" ({kept})" if kept else ""))
    console.print(
        f"false alarms per hour (cross-validated): {rep['false_alarms_per_hour']:.2f} "
        f"({rep['cv_false_alarms']} in {length}); {confidence:.0%} upper bound "
        f"{rep['false_alarms_per_hour_upper']:.2f}"
    )
    if "warning" in rep:
        console.print(f"[yellow]warning:[/] {rep['warning']}")
    if json_out:
        _write_json(json_out, rep)
    return rep


def deployment_line(rep: dict) -> str:
    """The stored false-alarm report of a calibration on robot logs, for 'rapt info'."""
    length = duration(rep.get("minutes", 0.0) * 60)
    line = (
        f"deployment false alarms (calibrated on {length} of logs: {rep.get('source', '?')}): "
        f"{rep['false_alarms_per_hour']:.2f} per hour cross-validated "
        f"({rep['cv_false_alarms']} in {length}), {rep.get('confidence', 0.95):.0%} upper bound "
        f"{rep['false_alarms_per_hour_upper']:.2f} per hour; target "
        f"{rep.get('target_per_hour', float('nan')):g} per hour"
    )
    if rep.get("warning"):
        line += f"\n  [yellow]warning:[/] {rep['warning']}"
    return line


def calibrate_logs(
    checkpoint: Path = typer.Argument(..., help="Checkpoint directory (its gates are refitted)."),
    logs: list[Path] = typer.Argument(..., help="Verified nominal robot logs."),
    mapping: str | None = typer.Option(None, "--mapping", "-m", help=MAPPING_HELP),
    target_per_hour: float | None = typer.Option(
        None, help="False alarms per hour to show (and, in per_hour mode, to calibrate for)."
    ),
    confidence: float = typer.Option(0.95, help="Confidence of the upper bound."),
    chunk_s: float = typer.Option(10.0, help="Piece length for the cross-validated alarm count."),
    mode: str | None = typer.Option(None, help="Gate mode (default: keep the checkpoint's)."),
    target_far: float | None = typer.Option(None, help="Episode false-alarm rate (target_far)."),
    k_local: float | None = typer.Option(None, help="Per-dimension margin in sigmas."),
    k_global: float | None = typer.Option(None, help="Global margin in sigmas."),
    use_range: bool | None = typer.Option(
        None, "--range/--no-range", help="Range gate on or off (default: keep)."
    ),
    warmup: int | None = typer.Option(None, help="Steps after reset with the model gates masked."),
    persistence: str | None = typer.Option(None, help="K/N persistence rule, e.g. 3/5."),
    latch: bool | None = typer.Option(None, "--latch/--no-latch", help="Latch alarms."),
    cusum: bool | None = typer.Option(
        None, "--cusum/--no-cusum", help="per_hour mode: the evidence-accumulation gate."
    ),
    max_gap_ms: float | None = typer.Option(None, help="Silence that counts as a gap."),
    out: Path | None = typer.Option(None, help="Write to another directory (default: in place)."),
    json_out: Path | None = typer.Option(None, "--json", help="Write the report as JSON here."),
    start: float | None = typer.Option(None, help=START_HELP),
    end: float | None = typer.Option(None, help=START_HELP),
) -> None:
    """Refit the gates on nominal real logs; report false alarms per hour with a confidence bound.

    Every gate setting not given here keeps the value of the checkpoint's existing calibration.
    """
    from dataclasses import fields

    from rapt.calibrate import GateConfig
    from rapt.checkpoint import Checkpoint

    gate_opts = dict(
        mode=mode, target_far=target_far, k_local=k_local, k_global=k_global,
        use_range=use_range, warmup_steps=warmup, persistence=persistence, latch=latch,
    )  # fmt: skip
    known = {f.name for f in fields(GateConfig)}
    if "target_per_hour" in known:
        gate_opts["target_per_hour"] = target_per_hour  # the calibration's own target rate
    if cusum is not None:  # refused by recalibration_config where GateConfig has no such gate
        gate_opts["use_cusum"] = cusum
    cfg, changed = recalibration_config(Checkpoint.load(checkpoint), **gate_opts)
    kept = "set here: " + ", ".join(changed) + "; the rest kept" if changed else "kept"
    run_calibrate_logs(
        checkpoint, logs, mapping, cfg, target_per_hour, confidence, chunk_s, max_gap_ms, out,
        json_out, start, end, kept=kept,
    )  # fmt: skip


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
    staleness: bool = typer.Option(False, help=STALENESS_HELP),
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
