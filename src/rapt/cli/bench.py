"""``rapt bench``: RAPT against the paper's baselines on the G1 tasks, one command to a report;
``rapt bench report RESULTS.json`` re-renders the report of a saved run."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

import typer

from rapt.cli._common import Commands, console

bench_app = Commands(
    no_args_is_help=False,
    help="Collect, train, calibrate and evaluate every detector; write results.json, results.md, "
    "report.html. 'rapt bench report RESULTS.json' re-renders the report of a saved run.",
)  # fmt: skip


commands = Commands()
"""'rapt ablate', added to the top level by :mod:`rapt.cli.main` (``bench_app`` is 'rapt bench')."""


@bench_app.callback(invoke_without_command=True)
def bench(
    ctx: typer.Context,
    task: str = typer.Option("velocity", help="G1 task: velocity or dance."),
    policy: str = typer.Option("ppo", help="Policy driving the robot: ppo or fastsac."),
    seeds: int = typer.Option(
        3, help="Number of seeds (0..N-1); results are mean ± std over them."
    ),
    out: Path = typer.Option(
        Path("runs/bench"), "--out", "-o", help="Output directory (data cached in OUT/data)."
    ),
    quick: bool = typer.Option(
        False, help="One seed, short episodes, small models: minutes on 2 cores."
    ),
    detectors: str = typer.Option(
        "all", help="Comma-separated: rapt_fd, rapt_recon, iforest, deepsvdd, lstm_vae, patchad."
    ),
    protocol_b: bool = typer.Option(
        True, "--protocol-b/--no-protocol-b", help="Also deploy on the shifted domain (Table 2)."
    ),
    workers: int = typer.Option(2, help="Simulation worker processes."),
    backend: str = typer.Option("local", help="Where collection runs: local or ray."),
    address: str = typer.Option(None, help="Ray cluster address (default: start a local one)."),
    test_nominal: int = typer.Option(
        None, help="Override the number of nominal test episodes per seed."
    ),
    test_faulted: int = typer.Option(
        None, help="Override the number of faulted test episodes per seed."
    ),
    max_updates: int = typer.Option(None, help="Override RAPT's optimiser updates."),
    rapt_gates: str = typer.Option("envelope", help="RAPT's calibration: envelope (the paper's "
                                   "rule, as the baselines) or per_hour (tail models + CUSUM)."),
    target_per_hour: float = typer.Option(0.1, help="False alarms per hour for --rapt-gates "
                                          "per_hour."),
) -> None:
    """Collect, train, calibrate and evaluate every detector; write results.json, results.md, report.html."""
    if ctx.invoked_subcommand is not None:  # 'rapt bench report ...': the subcommand's job
        return
    from rapt.bench.config import DETECTORS, BenchConfig
    from rapt.bench.run import run_bench

    chosen = (
        DETECTORS
        if detectors == "all"
        else tuple(d.strip() for d in detectors.split(",") if d.strip())
    )
    overrides = dict(task=task, policy=policy, detectors=chosen, protocol_b=protocol_b, workers=workers,
                     backend=backend, address=address, rapt_gates=rapt_gates,
                     target_per_hour=target_per_hour)  # fmt: skip
    for k, v in (
        ("test_nominal", test_nominal),
        ("test_faulted", test_faulted),
        ("max_updates", max_updates),
    ):
        if v is not None:
            overrides[k] = v
    if quick:
        cfg = BenchConfig.quick(extra={"quick": True}, **overrides)
    else:
        cfg = BenchConfig(seeds=tuple(range(seeds)), **overrides)
    command = "rapt " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    results = run_bench(cfg, out, command=command, log=console.print)
    console.print(f"done in {results['wall_s']:.0f} s: {out / 'results.json'}"
                  + "".join(f", {p}" for p in results.get("files", {}).values()))  # fmt: skip


@bench_app.command("report")
def report(
    results: Path = typer.Argument(..., help="results.json written by 'rapt bench'."),
    out: Path = typer.Option(None, "--out", "-o", help="Output directory (default: the results file's)."),
) -> None:
    """Re-render results.md and report.html from a saved results.json."""
    import json

    from rapt.bench.report import write_report
    from rapt.errors import DataError

    try:
        data = json.loads(results.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise DataError(f"cannot read {results}: {exc}; pass the results.json of a 'rapt bench' run") from exc
    for kind, path in write_report(data, out or results.parent).items():
        console.print(f"{kind}: {path}")


@commands.command("ablate")
def ablate(
    task: str = typer.Option("velocity", help="G1 task: velocity or dance."),
    out: Path = typer.Option(Path("runs/ablate"), "--out", "-o", help="Output directory (data cached in OUT/data)."),
    size: str = typer.Option("reduced", help="reduced (a laptop: tiny models, small data) or full (a cluster)."),
    seeds: int = typer.Option(None, help="Seeds per design row (default: 3 reduced, 4 full)."),
    backend: str = typer.Option("local", help="Where the trainings run: local or ray."),
    address: str = typer.Option(None, help="Ray cluster address (default: start a local one)."),
    workers: int = typer.Option(2, help="Parallel trainings (local processes or local Ray CPUs)."),
) -> None:
    """The paper's Taguchi L12 design study: main effect of six design factors on Safety Score and AUROC."""
    from rapt.bench.ablate import AblationConfig, run_ablation
    from rapt.errors import ConfigError

    if size not in ("reduced", "full"):
        raise ConfigError(f"--size {size!r}; choose reduced or full")
    kw = {"task": task} if seeds is None else {"task": task, "seeds": tuple(range(seeds))}
    cfg = AblationConfig.reduced(**kw) if size == "reduced" else AblationConfig.full(**kw)
    res = run_ablation(cfg, out, backend=backend, workers=workers, address=address, log=console.print)
    console.print((out / "ablation.md").read_text())
    console.print(f"done in {res['wall_s']:.0f} s: {out / 'ablation.json'}, {out / 'ablation.md'}")


@bench_app.command("false-alarms")
def false_alarms(
    out: Path = typer.Option(Path("runs/false-alarms"), "--out", "-o",
                             help="Output directory (data cached in OUT/data)."),
    task: str = typer.Option("velocity", help="G1 task: velocity or dance."),
    split: str = typer.Option("dev", help="dev: the sets design decisions are made on; test: the "
                              "held-out sets (10 h of nominal walking), scored once at the end; test2 to test9: further held-out "
                              "sets with fresh seeds, one for each later change."),
    preset: str = typer.Option("cpu", help="RAPT network size."),
    target_per_hour: float = typer.Option(0.1, help="False alarms per hour to calibrate for."),
    workers: int = typer.Option(2, help="Simulation worker processes."),
    test_nominal: int = typer.Option(1800, help="Nominal test episodes of 20 s (1,800: 10 h)."),
    test_faulted: int = typer.Option(400, help="Faulted test episodes of 20 s."),
    calib: int = typer.Option(300, help="Nominal calibration episodes of 20 s."),
    train: int = typer.Option(160, help="Nominal training episodes of 20 s."),
    max_updates: int = typer.Option(2000, help="RAPT optimiser updates."),
    protocol_b: bool = typer.Option(True, "--protocol-b/--no-protocol-b",
                                    help="Also deploy on the Protocol B domains (shifted, mjlab)."),
) -> None:
    """False alarms per hour on long nominal runs and the faults caught, per gate configuration,
    in simulation and on the shifted domain (Protocol B) after deployment adaptation."""
    from rapt.bench.false_alarms import StudyConfig, run_study

    cfg = StudyConfig(task=task, preset=preset, target_per_hour=target_per_hour, workers=workers,
                      test_nominal=test_nominal, test_faulted=test_faulted, calib=calib, train=train,
                      max_updates=max_updates,
                      protocol_b=protocol_b)  # fmt: skip
    result = run_study(out, cfg, split, log=console.print)
    console.print(f"written {out / f'results_{split}.md'} in {result['seconds']:.0f} s")
