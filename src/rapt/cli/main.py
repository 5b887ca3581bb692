"""``rapt``: train, calibrate, evaluate and inspect deployment monitors."""

from __future__ import annotations

from enum import Enum
from pathlib import Path

import typer

from rapt.cli._common import Commands, console, declared_schema, dump_json, metrics_table
from rapt.cli._common import schema_options as _schema_opts

app = Commands(
    help="rapt-monitor: calibrated out-of-distribution monitoring for learned robot policies.",
    no_args_is_help=True,
)


class Objective(str, Enum):
    reconstruction = "reconstruction"
    forward_dynamics = "forward_dynamics"


_SO = _schema_opts()


@app.command()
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
    channel_mask: bool = typer.Option(False, "--channel-mask", help="Train with random channel "
                                      "groups hidden (a mask indicator input), so that a "
                                      "substituted sensor is predicted from the other channels "
                                      "(cross-channel reconstruction, docs/monitor.md)."),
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
    declared = declared_schema(eps.dim_names, schema if schema is not None else eps.channels,
                         schema_file, roles, urdf, joint_offsets, gyro_range, action_clip)  # fmt: skip
    cfg = TrainConfig(max_updates=max_updates, batch_size=batch_size, window=window, lr=lr, seed=seed,
                      device=device, threads=threads)
    if channel_mask and (declared is not None or schema is not None):  # groups hidden together
        from dataclasses import replace

        eps = replace(eps, channels=declared if declared is not None else schema)
    split = split_episodes(eps, (1 - cfg.val_fraction - cfg.calib_fraction, cfg.val_fraction,
                                 cfg.calib_fraction), seed=seed)
    auto = preset == "auto"
    if auto and resume:
        from rapt.errors import ConfigError

        raise ConfigError("--resume continues one model's training; with --preset auto several "
                          "candidates train: name the preset the first run chose (rapt info OUT)")
    model = None if auto else make_preset(preset, eps.obs_dim, eps.action_dim,
                                          objective=objective.value, channel_mask=channel_mask)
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
            lambda name, n: console.print(f"auto: training candidate {name} ({n:,} parameters)")),
            channel_mask=channel_mask)
    else:
        ckpt = train_model(split.train, split.val, model, cfg, out_dir=out, resume=resume)
    if schema is not None:
        ckpt = ckpt.with_channels(schema)
    if declared is not None:
        ckpt = ckpt.with_channels(declared)
    cv = None
    if calibrate:
        import warnings

        from rapt.cli._train_report import heldout_cv
        from rapt.data import Episodes

        with warnings.catch_warnings(record=True) as caught:  # shown after the held-out figure
            warnings.simplefilter("always")
            ckpt, cal = calibrate_checkpoint(ckpt, split.calib)
            cv = heldout_cv(ckpt, Episodes.concat([split.val, split.calib]), cal.config)
        ckpt.train_config["heldout_cv"] = cv
    ckpt.save(out)
    from rapt.cli._train_report import train_summary

    for line in train_summary(ckpt.train_config, cv, None):  # the target is the one in cv
        console.print(line, highlight=False)
    for w in caught if calibrate else []:
        warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    console.print(f"best validation NLL {ckpt.train_config['best_val_nll']:.4f} after "
                  f"{ckpt.train_config['updates']} updates; checkpoint written to {out}")
    if calibrate and schema is not None:  # robot logs: does train's own calibration hold?
        from rapt.cli.robot import report_log_calibration

        report_log_calibration(ckpt, split)


@app.command()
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


# every other command lives in a module of its own, in a Commands group added here; each imports
# its stack only when it runs, so 'rapt --help' works on the base install
from rapt.cli import bench, calibrate, explain, robot, serve, sim  # noqa: E402

for _group in (calibrate.commands, robot.commands, explain.commands, serve.commands,
               bench.commands):  # fmt: skip
    app.add_typer(_group)
app.add_typer(explain.diagnose, name="diagnose")
app.add_typer(bench.bench_app, name="bench")
app.add_typer(sim.app, name="sim", help="G1 MuJoCo simulation: assets, collection, playback.")


if __name__ == "__main__":
    app()
