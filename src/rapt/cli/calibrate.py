"""``rapt calibrate``: refit the gates on nominal episodes or robot logs; ``rapt info``.

One command for both kinds of data, with one set of defaults: every gate setting not given keeps
the checkpoint's current value (the :class:`rapt.calibrate.GateConfig` defaults when it was never
calibrated). The gate options are generated from ``GateConfig`` (:mod:`rapt.cli._gates`).
``rapt calibrate-logs`` is the same command under its older name.
"""

from __future__ import annotations

from pathlib import Path

import typer

from rapt.calibrate import GateConfig
from rapt.cli._common import (
    Commands,
    calibration_lines,
    console,
    declared_schema,
    dump_json,
    schema_options,
)
from rapt.cli._gates import with_gate_options

commands = Commands()
_SC = schema_options()
LOG_OPTIONS = ("--mapping", "--start", "--end", "--chunk-s", "--max-gap-ms")


def _is_log(path: Path) -> bool:
    try:
        from rapt.robot_io.train_logs import is_log
    except ImportError:  # no robot extra: only --from-logs or --mapping say so
        return False
    return is_log(path)


def _write_json(path: Path, obj) -> None:
    from rapt._atomic import atomic_path

    with atomic_path(path) as tmp:
        tmp.write_text(dump_json(obj))


def calibrate(
    checkpoint: Path = typer.Argument(..., help="Checkpoint directory (its gates are refitted)."),
    nominal: list[Path] = typer.Argument(..., help="Verified nominal data: one episode file (sim "
                                         "batch), or robot logs (MCAP, ROS 1/2 bag, CSV deploy "
                                         "log), whose false alarms per hour are cross-validated."),
    adapt: bool = typer.Option(False, "--adapt", help="Episodes of deployment data: adapt the "
                               "existing calibration's score scale per dimension instead of "
                               "refitting (minutes of data are enough)."),
    declared_envelope: bool = typer.Option(True, "--declared-envelope/--observed-range",
                                           help="Range gate from the checkpoint's declared "
                                           "channel envelope where there is one."),
    out: Path | None = typer.Option(None, help="Write to another directory (default: in place)."),
    json_out: Path | None = typer.Option(None, "--json", help="Write the report as JSON here."),
    from_logs: bool = typer.Option(False, "--from-logs", help="NOMINAL are robot logs (found "
                                   "from the file type otherwise)."),
    mapping: str | None = typer.Option(None, "--mapping", "-m", help="Robot logs: mapping YAML, "
                                       "or 'g1' for the built-in Unitree G1 LowState mapping."),
    start: float | None = typer.Option(None, help="Robot logs: seconds from the log start."),
    end: float | None = typer.Option(None, help="Robot logs: seconds from the log start."),
    chunk_s: float | None = typer.Option(None, help="Robot logs: piece length in seconds for the "
                                         "cross-validated alarm count (default 10)."),
    max_gap_ms: float | None = typer.Option(None, help="Robot logs: silence that counts as a gap "
                                            "(default: 2 periods)."),
    schema_file: Path | None = _SC["schema_file"],
    roles: Path | None = _SC["roles"],
    urdf: Path | None = _SC["urdf"],
    joint_offsets: Path | None = _SC["joint_offsets"],
    gyro_range: float | None = _SC["gyro_range"],
    action_clip: float | None = _SC["action_clip"],
    *,
    gates: dict,
) -> None:
    """Refit the gate thresholds on nominal episodes or robot logs, without retraining.

    Every gate setting not given keeps the checkpoint's current value (else the default shown).
    """
    from rapt.checkpoint import Checkpoint
    from rapt.errors import ConfigError

    ckpt = Checkpoint.load(checkpoint)
    if adapt and gates:
        raise ConfigError(f"gate settings {sorted(gates)} given with --adapt, which keeps the "
                          "existing calibration's gates; recalibrate without --adapt to change "
                          "them")  # fmt: skip
    from rapt.monitor.calibrate import recalibration_config

    cfg, changed = recalibration_config(ckpt, **gates)
    kept = ("set here: " + ", ".join(changed) + "; the rest kept") if changed else "kept"
    schema_given = [o for o, v in (("--schema", schema_file), ("--roles", roles), ("--urdf", urdf),
                                   ("--joint-offsets", joint_offsets), ("--gyro-range", gyro_range),
                                   ("--action-clip", action_clip)) if v is not None]  # fmt: skip
    logs = from_logs or mapping is not None or any(_is_log(p) for p in nominal)
    where = out or checkpoint
    if logs:
        if schema_given:
            raise ConfigError(f"{', '.join(schema_given)} apply to episode files; for robot logs "
                              "put 'urdf:', 'gyro_range:', 'action_clip:' or 'envelope:' in the "
                              "mapping")  # fmt: skip
        if adapt or not declared_envelope:
            raise ConfigError("--adapt and --observed-range apply to episode files; leave them "
                              "out for robot logs")  # fmt: skip
        from rapt._text import duration
        from rapt.robot_io.calibrate_logs import calibrate_from_logs, load_logs

        eps = load_logs(nominal, ckpt, mapping, max_gap_ms, start, end)
        ckpt, dep = calibrate_from_logs(ckpt, eps, cfg, 10.0 if chunk_s is None else chunk_s)
        console.print(f"calibrated on {duration(dep.minutes * 60)} of nominal logs "
                      f"({dep.segments} segment(s)) -> {where}")  # fmt: skip
        report = dep.to_dict()
    else:
        given = [o for o, v in zip(LOG_OPTIONS, (mapping, start, end, chunk_s, max_gap_ms))
                 if v is not None]  # fmt: skip
        if given:
            raise ConfigError(f"{', '.join(given)} apply to robot logs, and {nominal[0]} is an "
                              "episode file; add --from-logs if it is a log, or leave them out")
        if len(nominal) != 1:
            raise ConfigError(f"{len(nominal)} episode files given; give one (or robot logs)")
        ckpt, report = _calibrate_episodes(ckpt, nominal[0], cfg, adapt, declared_envelope,
                                           schema_file, roles, urdf, joint_offsets, gyro_range,
                                           action_clip)  # fmt: skip
    ckpt.save(where)
    for i, line in enumerate(calibration_lines(ckpt.calibration)):
        if i == 0 and not logs:
            line += f" -> {where}"
        if line.startswith("gates: ") and not adapt:
            line += f" ({kept})"
        console.print(line)
    if json_out:
        _write_json(json_out, report)


def _calibrate_episodes(ckpt, nominal: Path, cfg, adapt, declared_envelope, *schema):
    """Calibrate (or adapt) ``ckpt`` on one episode file; returns it and the report dict."""
    from rapt.data import Episodes
    from rapt.monitor.calibrate import adapt_checkpoint, calibrate_checkpoint

    eps = Episodes.load(nominal)
    declared = declared_schema(ckpt.dim_names, ckpt.channels or eps.channels, *schema)
    if declared is not None:
        if adapt:
            from rapt.errors import ConfigError

            raise ConfigError("--schema, --roles, --urdf and the envelope options change the "
                              "range gate; --adapt keeps the existing calibration: recalibrate "
                              "without --adapt first")  # fmt: skip
        ckpt = ckpt.with_channels(declared)
    if adapt:
        ckpt, cal = adapt_checkpoint(ckpt, eps)
    else:
        ckpt, cal = calibrate_checkpoint(ckpt, eps, cfg, declared_envelope=declared_envelope)
    return ckpt, cal.report.to_dict()


def calibrate_command(config_cls: type = GateConfig):
    """The ``calibrate`` command with the gate options of ``config_cls``."""
    return with_gate_options(calibrate, config_cls)


commands.command("calibrate")(calibrate_command())
commands.command("calibrate-logs", help="The same as 'rapt calibrate' (its older name for robot "
                 "logs).")(calibrate_command())  # fmt: skip


@commands.command()
def info(checkpoint: Path = typer.Argument(..., help="Checkpoint directory.")) -> None:
    """Summarise a checkpoint: model, data layout, training and calibration."""
    from rapt.checkpoint import Checkpoint
    from rapt.model import parameter_count

    ck = Checkpoint.load(checkpoint)
    m = ck.model
    console.print(f"[bold]{checkpoint}[/]")
    console.print(f"model: {m.objective}, embed {m.embed_dim}, {m.n_blocks} blocks/side, latent "
                  f"{m.latent_dim}, {parameter_count(m):,} parameters")  # fmt: skip
    console.print(f"observation: {m.obs_dim} dims at {1 / ck.dt:g} Hz; actions: {m.action_dim}")
    console.print(f"dims: {', '.join(ck.dim_names[:8])}{' ...' if len(ck.dim_names) > 8 else ''}")
    if ck.history:
        h = ck.history[-1]
        console.print(f"training: {ck.train_config.get('updates')} updates, best val NLL "
                      f"{ck.train_config.get('best_val_nll', float('nan')):.4f}, "
                      f"{h['seconds']:.0f} s")  # fmt: skip
        from rapt.cli._train_report import train_summary

        for line in train_summary(ck.train_config, ck.train_config.get("heldout_cv"), None):
            console.print(line, highlight=False)
    if ck.calibration is None:
        console.print("calibration: [yellow]none[/] (run 'rapt calibrate')")
    else:
        console.print(f"calibration: {ck.calibration.report.mode}")
        for line in calibration_lines(ck.calibration):
            console.print(f"  {line}", highlight=False)
    if ck.channels is not None:
        declared = sum(1 for x in ck.channels.channels if x.has_envelope)
        console.print(f"channels: {ck.channels.source}, {declared} of {len(ck.channels)} with a "
                      "declared envelope")


__all__ = ["calibrate", "calibrate_command", "commands", "info"]
