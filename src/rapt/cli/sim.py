"""``rapt sim``: install the G1 assets, collect episodes, play and render one episode."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

FAULTS_HELP = "none | all | NAME[,NAME...]; episode i gets the (i mod n)-th fault."

app = typer.Typer(
    help="G1 simulation: assets, dataset collection, rendering.", no_args_is_help=True
)


def _fail(msg: str) -> None:
    typer.secho(f"error: {msg}", fg=typer.colors.RED, err=True)
    raise typer.Exit(2)


@app.command("install-assets")
def install_assets_cmd(
    check: Annotated[
        bool, typer.Option("--check", help="Only report whether the assets are found.")
    ] = False,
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
        _fail(f"pip exited with status {rc}; run the command above by hand to see why")
    if not (assets_available() and mjlab_available()):
        _fail("pip succeeded but the asset files are still not found; check the environment")
    typer.echo("assets installed")


@app.command()
def collect(
    out: Annotated[
        Path, typer.Option("--out", help="Output file (.npz, .h5, .parquet) or CSV dir.")
    ],
    task: Annotated[str, typer.Option(help="velocity | dance")] = "velocity",
    policy: Annotated[str, typer.Option(help="ppo | fastsac")] = "ppo",
    episodes: Annotated[int, typer.Option(help="Number of episodes.")] = 10,
    seconds: Annotated[
        float, typer.Option(help="Episode length (s) unless the robot falls.")
    ] = 10.0,
    faults: Annotated[str, typer.Option(help=FAULTS_HELP)] = "none",
    workers: Annotated[
        int, typer.Option(help="Worker processes (results do not depend on it).")
    ] = 1,
    seed: Annotated[
        int, typer.Option(help="Base seed; episode i uses a seed derived from (seed, i).")
    ] = 0,
    randomize: Annotated[
        bool, typer.Option(help="Nominal domain randomisation and sensor noise.")
    ] = True,
    stop_on_fall: Annotated[bool, typer.Option(help="End an episode when the robot falls.")] = True,
    progress: Annotated[bool, typer.Option(help="Show a progress bar.")] = True,
    backend: Annotated[
        str, typer.Option(help="local (processes) | ray (Ray tasks; needs the ray extra).")
    ] = "local",
    address: Annotated[
        str | None,
        typer.Option(
            help="Ray cluster to use: auto, HOST:6379 or ray://HOST:10001 "
            "(default: $RAY_ADDRESS, else a local Ray with --workers CPUs)."
        ),
    ] = None,
    robot_model: Annotated[
        str,
        typer.Option(
            "--robot-model",
            help="G1 model the policies drive: holosoma (their own sim2sim MJCF) | mjlab "
            "(mjlab's G1 MJCF: a model-to-model gap).",
        ),
    ] = "holosoma",
) -> None:
    """Collect episodes (nominal or faulted) and write them in the core episode format."""
    from rapt.errors import RaptError
    from rapt.sim.collect import collect as run_collect
    from rapt.sim.collect import save_atomic
    from rapt.sim.randomize import NO_RANDOMIZATION

    try:
        eps = run_collect(
            task=task, policy=policy, episodes=episodes, seconds=seconds, faults=faults,
            workers=workers, seed=seed, stop_on_fall=stop_on_fall, progress=progress,
            randomization=None if randomize else NO_RANDOMIZATION, backend=backend,
            address=address, robot_model=robot_model,
        )  # fmt: skip
    except RaptError as exc:
        _fail(str(exc))
    save_atomic(eps, out)
    _summary(eps)
    typer.echo(f"wrote {len(eps)} episodes ({eps.n_steps} steps at 50 Hz) to {out}")


def _summary(eps) -> None:
    """Falls per fault category, printed as a small table."""
    from rich.console import Console
    from rich.table import Table

    table = Table("fault", "episodes", "falls", "mean fall delay (s)")
    for name in dict.fromkeys(eps.faults):
        idx = [i for i, f in enumerate(eps.faults) if f == name]
        falls = [eps.meta[i]["fall_step"] for i in idx if eps.meta[i]["fall_step"] >= 0]
        delays = [eps.meta[i]["fall_step"] - max(int(eps.onsets[i]), 0) for i in idx
                  if eps.meta[i]["fall_step"] >= 0]  # fmt: skip
        mean = f"{0.02 * sum(delays) / len(delays):.2f}" if delays else "-"
        table.add_row(name, str(len(idx)), str(len(falls)), mean)
    Console(stderr=True).print(table)


@app.command()
def play(
    out: Annotated[
        Path, typer.Option("--out", help="video.mp4, or a directory for PNG keyframes.")
    ],
    task: Annotated[str, typer.Option(help="velocity | dance")] = "velocity",
    policy: Annotated[str, typer.Option(help="ppo | fastsac")] = "ppo",
    seconds: Annotated[float, typer.Option(help="Episode length (s).")] = 10.0,
    fault: Annotated[str, typer.Option(help="none or one fault name.")] = "none",
    severity: Annotated[
        float | None, typer.Option(help="Fault severity in [0, 1] (default: random).")
    ] = None,
    onset: Annotated[float | None, typer.Option(help="Fault onset (s) (default: random).")] = None,
    seed: Annotated[int, typer.Option(help="Episode seed.")] = 0,
    fps: Annotated[int, typer.Option(help="Frames per second of the video (<= 50).")] = 15,
    keyframes: Annotated[int, typer.Option(help="PNG keyframes when --out is a directory.")] = 8,
    width: Annotated[int, typer.Option()] = 480,
    height: Annotated[int, typer.Option()] = 360,
) -> None:
    """Run one episode with an optional fault and render it offscreen (MUJOCO_GL=osmesa)."""
    from rapt.errors import RaptError
    from rapt.sim.faults import parse_faults
    from rapt.sim.render import play_episode

    try:
        names = parse_faults(fault)
        if len(names) > 1:
            _fail(f"play takes one fault, got {fault!r}; pick one of them")
        rec, files = play_episode(
            out, task=task, policy=policy, seconds=seconds, fault=names[0] if names else None,
            severity=severity, onset_s=onset, seed=seed, fps=fps, keyframes=keyframes,
            width=width, height=height,
        )  # fmt: skip
    except RaptError as exc:
        _fail(str(exc))
    fell = f"fell at {rec.fall_step * 0.02:.2f} s" if rec.fall_step >= 0 else "did not fall"
    onset_txt = f", onset {rec.onset * 0.02:.2f} s" if rec.onset >= 0 else ""
    typer.echo(f"{task}/{policy} fault={rec.fault}{onset_txt}: {fell}; wrote {len(files)} file(s)")
    for f in files[:10]:
        typer.echo(f"  {f}")


from rapt.cli.serve import sim_serve  # noqa: E402

app.command("serve")(sim_serve)  # the G1 on a DDS bus (rapt.sim.dds_bridge)
