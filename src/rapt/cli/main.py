"""``rapt``: train, calibrate, evaluate and inspect deployment monitors."""

from __future__ import annotations

from enum import Enum
from pathlib import Path

import typer

from rapt.cli._common import calibration_lines, console, dump_json, friendly, metrics_table

app = typer.Typer(
    help="rapt-monitor: calibrated out-of-distribution monitoring for learned robot policies.",
    no_args_is_help=True,
    add_completion=False,
)


class Objective(str, Enum):
    reconstruction = "reconstruction"
    forward_dynamics = "forward_dynamics"


class Mode(str, Enum):
    per_hour = "per_hour"
    envelope = "envelope"
    target_far = "target_far"


def _gate_config(mode: Mode, target_far: float, k_local: float, k_global: float, use_range: bool,
                 warmup: int, persistence: str, latch: bool, target_per_hour: float = 0.1,
                 cusum: bool = True):  # fmt: skip
    from rapt.calibrate import GateConfig
    from rapt.errors import ConfigError

    try:
        k, n = (int(x) for x in persistence.split("/"))
    except ValueError:
        raise ConfigError(f"--persistence {persistence!r}; write K/N, e.g. 3/5 (1/1 is off)") from None
    return GateConfig(k_local=k_local, k_global=k_global, use_range=use_range, mode=mode.value,
                      target_far=target_far, warmup_steps=warmup, persistence_k=k,
                      persistence_n=n, latch=latch, target_per_hour=target_per_hour,
                      use_cusum=cusum)  # fmt: skip


def _schema_opts():
    """The options that declare what each channel is and its envelope (train and calibrate)."""
    return dict(
        schema_file=typer.Option(None, "--schema", help="Channel schema file (JSON/YAML with a "
                                 "'channels' list: name, role, joint, lo, hi, unit)."),
        roles=typer.Option(None, "--roles", help="Role map (JSON/YAML): {channel: role} or "
                           "{channel: {role: joint_vel, joint: left_knee, lo: .., hi: ..}}."),
        urdf=typer.Option(None, "--urdf", help="The robot's URDF or MJCF: joint position, "
                          "velocity and effort limits become the joint channels' envelopes."),
        joint_offsets=typer.Option(None, "--joint-offsets", help="With --urdf: JSON/YAML {joint: "
                                   "value} subtracted from joint positions in the data (a "
                                   "default pose)."),
        gyro_range=typer.Option(None, "--gyro-range", help="The IMU's full-scale range in rad/s "
                                "(34.9 for +-2000 deg/s): the gyro channels' envelope."),
        action_clip=typer.Option(None, "--action-clip", help="The policy's clip of its raw "
                                 "output: the last-action channels' envelope."),
    )


_SO, _SC = _schema_opts(), _schema_opts()  # train's and calibrate's


def _declared(dim_names, base, schema_file, roles, urdf, joint_offsets, gyro_range, action_clip):
    """The schema the options declare (None: none given and none in the data), printed."""
    from rapt.envelopes import load_schema_options, undeclared

    given = (schema_file, roles, urdf, joint_offsets, gyro_range, action_clip)
    if all(v is None for v in given):
        return None
    schema = load_schema_options(list(dim_names), base, schema_file=schema_file,
                                 roles_file=roles, urdf=urdf, joint_offsets=joint_offsets,
                                 gyro_range=gyro_range, action_clip=action_clip)  # fmt: skip
    left = undeclared(schema)
    console.print(f"channels: {len(schema) - len(left)} of {len(schema)} declare an envelope"
                  + (f"; {len(left)} rely on the observed range (e.g. {', '.join(left[:3])})"
                     if left else ""))  # fmt: skip
    return schema


def print_calibration(rep: dict, where: object) -> None:
    """Print the calibration's headline lines, naming where it was written."""
    for i, line in enumerate(calibration_lines(rep)):
        console.print(f"{line} -> {where}" if i == 0 else line)


@app.command()
@friendly
def train(
    data: list[Path] = typer.Argument(..., help="Nominal episodes (.npz, .h5, .parquet or CSV "
                                      "directory), or robot logs (MCAP, ROS 1 .bag, ROS 2 bag, CSV "
                                      "deploy log) with --mapping."),
    out: Path = typer.Option(..., "--out", "-o", help="Checkpoint directory to write."),
    mapping: str | None = typer.Option(None, "--mapping", "-m", help="Robot logs: mapping YAML "
                                       "(topics and fields to named channels), or 'g1'."),
    chunk_s: float | None = typer.Option(None, help="Robot logs: cut continuous segments into "
                                         "episodes of this many seconds (default 10)."),
    start: float | None = typer.Option(None, help="Robot logs: seconds from the log start."),
    end: float | None = typer.Option(None, help="Robot logs: seconds from the log start."),
    preset: str = typer.Option("auto", help="Network size: auto (sized to the amount of data and "
                               "chosen on validation, docs/core.md), cpu, small, tiny, micro or "
                               "paper."),
    objective: Objective = typer.Option(Objective.reconstruction, help="What the model predicts."),
    max_updates: int = typer.Option(2000, help="Upper bound on optimiser updates."),
    batch_size: int = typer.Option(32, help="Windows per update."),
    window: int = typer.Option(64, help="Steps per training window (after burn-in)."),
    lr: float = typer.Option(1e-3, help="AdamW learning rate."),
    seed: int = typer.Option(0, help="Seed for the split, initialisation and sampling."),
    device: str = typer.Option("auto", help="auto (CUDA when available), cpu, cuda or cuda:N."),
    threads: int = typer.Option(0, help="torch threads; 0 chooses (RAPT_THREADS or OMP_NUM_THREADS "
                                "where set, else 1 for a small model)."),
    resume: bool = typer.Option(False, help="Continue from the training state in --out."),
    calibrate: bool = typer.Option(True, help="Calibrate on the held-out calibration split."),
    schema_file: Path | None = _SO["schema_file"],
    roles: Path | None = _SO["roles"],
    urdf: Path | None = _SO["urdf"],
    joint_offsets: Path | None = _SO["joint_offsets"],
    gyro_range: float | None = _SO["gyro_range"],
    action_clip: float | None = _SO["action_clip"],
) -> None:
    """Train a monitor on nominal episodes; splits train / validation / calibration by episode."""
    from rapt.cli.robot import episodes_for_training
    from rapt.data import split_episodes
    from rapt.model import parameter_count
    from rapt.model import preset as make_preset
    from rapt.monitor.calibrate import calibrate_checkpoint
    from rapt.train.config import TrainConfig
    from rapt.train.trainer import train_model

    eps, schema = episodes_for_training(data, mapping, chunk_s, start, end)
    declared = _declared(eps.dim_names, schema if schema is not None else eps.channels,
                         schema_file, roles, urdf, joint_offsets, gyro_range, action_clip)  # fmt: skip
    cfg = TrainConfig(max_updates=max_updates, batch_size=batch_size, window=window, lr=lr, seed=seed,
                      device=device, threads=threads)
    split = split_episodes(eps, (1 - cfg.val_fraction - cfg.calib_fraction, cfg.val_fraction,
                                 cfg.calib_fraction), seed=seed)
    auto = preset == "auto"
    if auto and resume:
        from rapt.errors import ConfigError

        raise ConfigError("--resume continues one model's training; with --preset auto several "
                          "candidates train: name the preset the first run chose (rapt info OUT)")
    model = None if auto else make_preset(preset, eps.obs_dim, eps.action_dim, objective=objective.value)
    size = "sized to the data" if model is None else f"{parameter_count(model):,} parameters"
    console.print(f"{len(eps)} nominal episodes ({eps.n_steps} steps): train {len(split.train)}, "
                  f"val {len(split.val)}, calib {len(split.calib)}; preset {preset} "
                  f"({size}), objective {objective.value}")
    if schema is not None:
        from rapt.robot_io.train_logs import describe_split

        console.print(f"split: {describe_split(split)}")
    if model is None:
        from rapt.train.capacity import train_auto

        ckpt = train_auto(split.train, split.val, objective.value, cfg, out_dir=out, on_candidate=(
            lambda name, n: console.print(f"auto: training candidate {name} ({n:,} parameters)")))
    else:
        ckpt = train_model(split.train, split.val, model, cfg, out_dir=out, resume=resume)
    if schema is not None:
        ckpt = ckpt.with_channels(schema)
    if declared is not None:
        ckpt = ckpt.with_channels(declared)
    cv = None
    if calibrate:
        import warnings

        from rapt.calibrate import GateConfig
        from rapt.cli._train_report import heldout_cv
        from rapt.data import Episodes

        with warnings.catch_warnings(record=True) as caught:  # shown after the held-out figure
            warnings.simplefilter("always")
            ckpt, cal = calibrate_checkpoint(ckpt, split.calib)
            cv = heldout_cv(ckpt, Episodes.concat([split.val, split.calib]), GateConfig())
        ckpt.train_config["heldout_cv"] = cv
    ckpt.save(out)
    from rapt.cli._train_report import train_summary

    for line in train_summary(ckpt.train_config, cv, GateConfig().target_per_hour if cv else None):
        console.print(line, highlight=False)
    for w in caught if calibrate else []:
        warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    console.print(f"best validation NLL {ckpt.train_config['best_val_nll']:.4f} after "
                  f"{ckpt.train_config['updates']} updates; checkpoint written to {out}")
    if calibrate and schema is not None:  # robot logs: does train's own calibration hold?
        from rapt.cli.robot import report_log_calibration

        report_log_calibration(ckpt, split)


@app.command("calibrate")
@friendly
def calibrate_cmd(
    checkpoint: Path = typer.Argument(..., help="Checkpoint directory."),
    nominal: Path = typer.Argument(..., help="Verified nominal episodes (sim batch or real logs)."),
    mode: Mode = typer.Option(Mode.per_hour, help="per_hour: tail models for a target false-alarm "
                              "rate per hour; envelope: the paper's max + k*sigma; target_far: the "
                              "envelope scaled for a target episode false-alarm rate."),
    target_per_hour: float = typer.Option(0.1, help="per_hour mode: false alarms per hour of "
                                          "nominal operation (0.1: one in 10 hours)."),
    cusum: bool = typer.Option(True, "--cusum/--no-cusum", help="per_hour mode: the evidence-"
                               "accumulation gate for persistent small faults."),
    adapt: bool = typer.Option(False, "--adapt", help="NOMINAL is deployment data: adapt the "
                               "existing calibration's score scale per dimension instead of "
                               "refitting (minutes of data are enough)."),
    declared_envelope: bool = typer.Option(True, "--declared-envelope/--observed-range",
                                           help="Range gate from the checkpoint's declared "
                                           "channel envelope where there is one."),
    target_far: float = typer.Option(0.005, help="Episode false-alarm rate for target_far mode."),
    k_local: float = typer.Option(5.0, help="Per-dimension margin in sigmas."),
    k_global: float = typer.Option(3.0, help="Global margin in sigmas."),
    use_range: bool = typer.Option(True, "--range/--no-range", help="Include the range gate."),
    warmup: int = typer.Option(5, help="Steps after reset with the model gates masked."),
    persistence: str = typer.Option("1/1", help="K/N: alarm when K of the last N steps are beyond "
                                    "the boundary; thresholds are calibrated with this rule."),
    latch: bool = typer.Option(False, help="Keep an alarm raised until clear() or reset()."),
    out: Path | None = typer.Option(None, help="Write to another directory (default: in place)."),
    from_logs: bool = typer.Option(False, "--from-logs", help="NOMINAL is a robot log (MCAP, ROS 2 "
                                   "bag or CSV deploy log): report false alarms per hour."),
    mapping: str | None = typer.Option(None, "--mapping", "-m", help="With --from-logs: mapping "
                                       "YAML, or 'g1' for the built-in Unitree G1 LowState mapping."),
    start: float | None = typer.Option(None, help="With --from-logs: seconds from the log start."),
    end: float | None = typer.Option(None, help="With --from-logs: seconds from the log start."),
    chunk_s: float | None = typer.Option(None, help="With --from-logs: piece length in seconds for "
                                         "the cross-validated alarm count (default 10)."),
    range_undeclared: str = typer.Option("auto", "--range-undeclared", help="per_hour mode: the "
                                         "range gate on channels without a declared envelope. "
                                         "auto: where bounds fitted on 1/11 of the data hold on "
                                         "the rest; on: always; off: never."),
    schema_file: Path | None = _SC["schema_file"],
    roles: Path | None = _SC["roles"],
    urdf: Path | None = _SC["urdf"],
    joint_offsets: Path | None = _SC["joint_offsets"],
    gyro_range: float | None = _SC["gyro_range"],
    action_clip: float | None = _SC["action_clip"],
) -> None:
    """Refit the gate thresholds on nominal data without retraining."""
    cfg = _gate_config(mode, target_far, k_local, k_global, use_range, warmup, persistence, latch,
                       target_per_hour, cusum)  # fmt: skip
    if range_undeclared != "auto":
        from dataclasses import replace

        cfg = replace(cfg, range_undeclared=range_undeclared)
    schema_given = [o for o, v in (("--schema", schema_file), ("--roles", roles), ("--urdf", urdf),
                                   ("--joint-offsets", joint_offsets), ("--gyro-range", gyro_range),
                                   ("--action-clip", action_clip)) if v is not None]  # fmt: skip
    if from_logs and schema_given:
        from rapt.errors import ConfigError

        raise ConfigError(f"{', '.join(schema_given)} apply to episode files; for robot logs put "
                          "'urdf:', 'gyro_range:', 'action_clip:' or 'envelope:' in the mapping")
    if adapt and schema_given:
        from rapt.errors import ConfigError

        raise ConfigError(f"{', '.join(schema_given)} change the range gate's envelope; --adapt "
                          "keeps the existing calibration: recalibrate without --adapt first")
    if from_logs:
        from rapt.cli.robot import run_calibrate_logs

        if adapt or not declared_envelope:
            from rapt.errors import ConfigError

            raise ConfigError("--adapt and --observed-range apply to episode files; for robot logs "
                              "use 'rapt calibrate-logs'")
        return run_calibrate_logs(checkpoint, [nominal], mapping, cfg, out=out, start=start, end=end,
                                  chunk_s=10.0 if chunk_s is None else chunk_s)
    if mapping is not None or start is not None or end is not None or chunk_s is not None:
        from rapt.errors import ConfigError

        raise ConfigError("--mapping, --start, --end and --chunk-s read robot logs; add --from-logs "
                          "(NOMINAL is then an MCAP / bag / CSV log) or leave them out for episode "
                          "files")
    from rapt.checkpoint import Checkpoint
    from rapt.data import Episodes
    from rapt.monitor.calibrate import adapt_checkpoint, calibrate_checkpoint

    ckpt = Checkpoint.load(checkpoint)
    eps = Episodes.load(nominal)
    declared = _declared(ckpt.dim_names, ckpt.channels or eps.channels, schema_file, roles, urdf,
                         joint_offsets, gyro_range, action_clip)  # fmt: skip
    if declared is not None:
        ckpt = ckpt.with_channels(declared)
    if adapt:
        ckpt, cal = adapt_checkpoint(ckpt, eps)
    else:
        ckpt, cal = calibrate_checkpoint(ckpt, eps, cfg, declared_envelope=declared_envelope)
    ckpt.save(out or checkpoint)
    print_calibration(cal.report, out or checkpoint)


@app.command()
@friendly
def evaluate(
    checkpoint: Path = typer.Argument(..., help="Calibrated checkpoint directory."),
    data: Path = typer.Argument(..., help="Labelled episodes (nominal and anomalous)."),
    json_out: Path | None = typer.Option(None, "--json", help="Write the metrics as JSON here."),
    fpr: float = typer.Option(0.005, help="Episode FPR for the Safety Score."),
) -> None:
    """Score labelled episodes and print AUROC, Safety Score, delays and confusion counts."""
    from rapt.checkpoint import Checkpoint
    from rapt.data import Episodes
    from rapt.evaluate.report import evaluate as run_eval

    result = run_eval(Checkpoint.load(checkpoint), Episodes.load(data), fpr=fpr)
    result["safety_score"]["target_fpr"] = fpr
    console.print(metrics_table(result, f"{checkpoint} on {data}"))
    if json_out:
        from rapt._atomic import atomic_path

        with atomic_path(json_out) as tmp:
            tmp.write_text(dump_json(result))
        console.print(f"metrics written to {json_out}")


@app.command()
@friendly
def info(checkpoint: Path = typer.Argument(..., help="Checkpoint directory.")) -> None:
    """Summarise a checkpoint: model, data layout, training and calibration."""
    from rapt.checkpoint import Checkpoint
    from rapt.model import parameter_count

    ck = Checkpoint.load(checkpoint)
    m = ck.model
    console.print(f"[bold]{checkpoint}[/]")
    console.print(f"model: {m.objective}, embed {m.embed_dim}, {m.n_blocks} blocks/side, latent "
                  f"{m.latent_dim}, {parameter_count(m):,} parameters")
    console.print(f"observation: {m.obs_dim} dims at {1 / ck.dt:g} Hz; actions: {m.action_dim}")
    console.print(f"dims: {', '.join(ck.dim_names[:8])}{' ...' if len(ck.dim_names) > 8 else ''}")
    if ck.history:
        h = ck.history[-1]
        console.print(f"training: {ck.train_config.get('updates')} updates, best val NLL "
                      f"{ck.train_config.get('best_val_nll', float('nan')):.4f}, {h['seconds']:.0f} s")
        from rapt.cli._train_report import train_summary

        for line in train_summary(ck.train_config, ck.train_config.get("heldout_cv"), None):
            console.print(line, highlight=False)
    if ck.calibration is None:
        console.print("calibration: [yellow]none[/] (run 'rapt calibrate')")
    else:
        c = ck.calibration
        cfg, rep = c["config"], c["report"]
        if cfg["mode"] == "per_hour":
            gates = "local, global" + (", range" if cfg["use_range"] else "") + (
                ", cusum" if c.get("cusum_ref") is not None else "")
            line = (f"calibration: per_hour, target {cfg['target_per_hour']:g} false alarms/h on "
                    f"{rep['n_episodes']} episodes; gates {gates}")
            if "per_hour_upper_bound" in rep:
                line += (f"; held-out {rep['achieved_per_hour']:.2f}/h (upper bound "
                         f"{rep['per_hour_upper_bound']:.2f}/h over {rep['holdout_hours']:.1f} h)")
            console.print(line)
        else:
            console.print(f"calibration: {cfg['mode']} on {rep['n_episodes']} episodes, "
                          f"k_local {cfg['k_local']}, k_global {cfg['k_global']}, "
                          f"range {'on' if cfg['use_range'] else 'off'}, risk scale "
                          f"{c['risk_scale']:.3f}")
        if rep.get("deployment"):  # written by calibration on robot logs
            from rapt.cli.robot import deployment_line

            console.print(deployment_line(rep["deployment"]), highlight=False)
    if ck.channels is not None:
        declared = sum(1 for x in ck.channels.channels if x.has_envelope)
        console.print(f"channels: {ck.channels.source}, {declared} of {len(ck.channels)} with a "
                      "declared envelope")


@app.command()
@friendly
def export(
    checkpoint: Path = typer.Argument(..., help="Checkpoint directory."),
    out: Path | None = typer.Option(None, "--out", "-o", help="Output .onnx (default CHECKPOINT/monitor.onnx)."),
) -> None:
    """Export a self-contained ONNX model (x, h_in -> mu, log_var, h_out) with the contract in metadata."""
    from rapt.checkpoint import Checkpoint
    from rapt.export import export_onnx

    ck = Checkpoint.load(checkpoint)
    path = export_onnx(ck, out or checkpoint.parent / f"{checkpoint.name}.onnx")
    console.print(f"exported {path} ({path.stat().st_size / 1e6:.2f} MB, "
                  f"{'calibrated' if ck.calibration else 'uncalibrated'})")


@app.command()
@friendly
def synth(
    out: Path = typer.Argument(..., help="Episode file to write (.npz, .h5, .parquet or directory)."),
    episodes: int = typer.Option(100, help="Number of episodes."),
    seconds: float = typer.Option(10.0, help="Episode length in seconds."),
    faults: str = typer.Option("none", help="none, all, bias, freeze, scale or gain."),
    seed: int = typer.Option(0, help="Seed; episode i depends only on (seed, i)."),
    nominal_fraction: float = typer.Option(0.0, help="With --faults: this fraction of the episodes "
                                           "is nominal (a labelled test set)."),
) -> None:
    """Generate the synthetic coupled-oscillator system (for trying rapt without a simulator)."""
    from rapt.data import Episodes
    from rapt.data.synthetic import generate_oscillators

    n_nom = round(episodes * nominal_fraction) if faults != "none" else 0
    parts = [generate_oscillators(episodes - n_nom, seconds, faults, seed=seed)]
    if n_nom:
        parts.append(generate_oscillators(n_nom, seconds, "none", seed=seed + 7919))
    eps = Episodes.concat(parts)
    eps.save(out)
    console.print(f"{len(eps)} episodes ({eps.n_steps} steps, {eps.obs_dim} dims) -> {out}")


@app.command()
@friendly
def demo(
    out: Path = typer.Option(Path("runs/demo"), help="Where to write data and the checkpoint."),
    synthetic: bool = typer.Option(False, help="Use the synthetic system instead of the G1 simulator."),
    quick: bool = typer.Option(False, help="A smaller run (for smoke tests)."),
    target_per_hour: float = typer.Option(0.1, help="False alarms per hour of nominal operation "
                                          "to calibrate for."),
) -> None:
    """The main job: collect nominal data, train, calibrate, run faulted episodes, print results."""
    from rapt.demo import run_demo

    run_demo(out, synthetic=synthetic, quick=quick, target_per_hour=target_per_hour)


try:  # the simulator commands need the sim extra; the rest of the CLI works without it
    from rapt.cli.sim import app as _sim_app

    app.add_typer(_sim_app, name="sim", help="G1 MuJoCo simulation: assets, collection, playback.")
except ImportError:  # pragma: no cover
    pass


try:  # robot log commands (score, calibrate-logs, drift, monitor --replay, export-mcap)
    from rapt.cli.robot import register as _register_robot

    _register_robot(app)
except ImportError:  # pragma: no cover
    pass

try:  # explanation and diagnosis commands (saliency needs the train extra at run time)
    from rapt.cli.explain import register as _register_explain

    _register_explain(app)
except ImportError:  # pragma: no cover
    pass

from rapt.cli.serve import register as _register_serve  # noqa: E402

_register_serve(app)  # rapt serve: the monitor live on the robot's DDS bus

from rapt.cli.bench import register as _register_bench  # noqa: E402

_register_bench(app)


if __name__ == "__main__":
    app()
