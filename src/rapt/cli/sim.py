"""``rapt sim``: install the G1 assets, collect episodes, play and render one episode."""

from __future__ import annotations

from pathlib import Path

import typer

from rapt.cli._common import Commands, err_console
from rapt.errors import RaptError

FAULTS_HELP = ("none | all | alt | NAME[,NAME...]; episode i gets the (i mod n)-th fault (alt: the "
               "second implementations, held out of diagnosis training).")

app = Commands(help="G1 simulation: assets, dataset collection, rendering.", no_args_is_help=True)


@app.command("install-assets")
def install_assets_cmd(
    check: bool = typer.Option(False, "--check", help="Only report whether the assets are found."),
) -> None:
    """Install the holosoma and mjlab wheels (G1 MJCFs + ONNX policies) with pip --no-deps."""
    from rapt.sim.assets import assets_available, install_assets, install_hint, mjlab_available

    if check:
        ok = assets_available()
        typer.echo("assets: found" if ok else f"assets: missing; install with: {install_hint()}")
        if ok and not mjlab_available():
            typer.echo(
                f"mjlab G1 model (--robot-model mjlab): missing; add it with: {install_hint()}"
            )
        raise typer.Exit(0 if ok else 1)
    typer.echo(f"running: {install_hint()}")
    rc = install_assets()
    if rc != 0:
        raise RaptError(f"pip exited with status {rc}; run the command above by hand to see why")
    if not (assets_available() and mjlab_available()):
        raise RaptError(
            "pip succeeded but the asset files are still not found; check the environment"
        )
    typer.echo("assets installed")


@app.command()
def collect(
    out: Path = typer.Option(..., "--out", help="Output file (.npz, .h5, .parquet) or CSV dir."),
    task: str = typer.Option("velocity", help="velocity | dance"),
    policy: str = typer.Option("ppo", help="ppo | fastsac"),
    episodes: int = typer.Option(10, help="Number of episodes."),
    seconds: float = typer.Option(10.0, help="Episode length (s) unless the robot falls."),
    faults: str = typer.Option("none", help=FAULTS_HELP),
    workers: int = typer.Option(1, help="Worker processes (results do not depend on it)."),
    seed: int = typer.Option(0, help="Base seed; episode i uses a seed derived from (seed, i)."),
    randomize: bool = typer.Option(True, help="Nominal domain randomisation and sensor noise."),
    stop_on_fall: bool = typer.Option(True, help="End an episode when the robot falls."),
    progress: bool = typer.Option(True, help="Show a progress bar."),
    backend: str = typer.Option(
        "local", help="local (processes) | ray (Ray tasks; needs the ray extra)."
    ),
    address: str | None = typer.Option(
        None,
        help="Ray cluster to use: auto, HOST:6379 or ray://HOST:10001 "
        "(default: $RAY_ADDRESS, else a local Ray with --workers CPUs).",
    ),
    robot_model: str = typer.Option(
        "holosoma",
        "--robot-model",
        help="G1 model the policies drive: holosoma (their own sim2sim MJCF) | mjlab "
        "(mjlab's G1 MJCF: a model-to-model gap).",
    ),
) -> None:
    """Collect episodes (nominal or faulted) and write them in the core episode format."""
    from rapt.sim.collect import collect as run_collect
    from rapt.sim.collect import save_atomic
    from rapt.sim.randomize import NO_RANDOMIZATION

    eps = run_collect(
        task=task, policy=policy, episodes=episodes, seconds=seconds, faults=faults,
        workers=workers, seed=seed, stop_on_fall=stop_on_fall, progress=progress,
        randomization=None if randomize else NO_RANDOMIZATION, backend=backend,
        address=address, robot_model=robot_model,
    )  # fmt: skip
    save_atomic(eps, out)
    _summary(eps)
    typer.echo(f"wrote {len(eps)} episodes ({eps.n_steps} steps at 50 Hz) to {out}")


def _summary(eps) -> None:
    """Falls per fault category, printed as a small table."""
    from rich.table import Table

    table = Table("fault", "episodes", "falls", "mean fall delay (s)")
    for name in dict.fromkeys(eps.faults):
        idx = [i for i, f in enumerate(eps.faults) if f == name]
        falls = [eps.meta[i]["fall_step"] for i in idx if eps.meta[i]["fall_step"] >= 0]
        delays = [eps.meta[i]["fall_step"] - max(int(eps.onsets[i]), 0) for i in idx
                  if eps.meta[i]["fall_step"] >= 0]  # fmt: skip
        mean = f"{0.02 * sum(delays) / len(delays):.2f}" if delays else "-"
        table.add_row(name, str(len(idx)), str(len(falls)), mean)
    err_console.print(table)


@app.command()
def play(
    out: Path = typer.Option(..., "--out", help="video.mp4, or a directory for PNG keyframes."),
    task: str = typer.Option("velocity", help="velocity | dance"),
    policy: str = typer.Option("ppo", help="ppo | fastsac"),
    seconds: float = typer.Option(10.0, help="Episode length (s)."),
    fault: str = typer.Option("none", help="none or one fault name."),
    severity: float | None = typer.Option(None, help="Fault severity in [0, 1] (default: random)."),
    onset: float | None = typer.Option(None, help="Fault onset (s) (default: random)."),
    seed: int = typer.Option(0, help="Episode seed."),
    fps: int = typer.Option(15, help="Frames per second of the video (<= 50)."),
    keyframes: int = typer.Option(8, help="PNG keyframes when --out is a directory."),
    width: int = typer.Option(480),
    height: int = typer.Option(360),
) -> None:
    """Run one episode with an optional fault and render it offscreen (MUJOCO_GL=osmesa)."""
    from rapt.sim.faults import parse_faults
    from rapt.sim.render import play_episode

    names = parse_faults(fault)
    if len(names) > 1:
        raise RaptError(f"play takes one fault, got {fault!r}; pick one of them")
    rec, files = play_episode(
        out, task=task, policy=policy, seconds=seconds, fault=names[0] if names else None,
        severity=severity, onset_s=onset, seed=seed, fps=fps, keyframes=keyframes,
        width=width, height=height,
    )  # fmt: skip
    fell = f"fell at {rec.fall_step * 0.02:.2f} s" if rec.fall_step >= 0 else "did not fall"
    onset_txt = f", onset {rec.onset * 0.02:.2f} s" if rec.onset >= 0 else ""
    typer.echo(f"{task}/{policy} fault={rec.fault}{onset_txt}: {fell}; wrote {len(files)} file(s)")
    for f in files[:10]:
        typer.echo(f"  {f}")


from rapt.cli.serve import sim_serve  # noqa: E402

app.command("serve")(sim_serve)  # the G1 on a DDS bus (rapt.sim.dds_bridge)
