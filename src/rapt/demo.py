"""The main job, end to end: nominal data -> train -> calibrate -> faulted episodes -> results."""

from __future__ import annotations

import time
from pathlib import Path

from rapt.evaluate.tables import calibration_lines, console, dump_json, metrics_table


def _synthetic_data(out: Path, quick: bool):
    from rapt.data import Episodes
    from rapt.data.synthetic import generate_oscillators

    n = 40 if quick else 160
    nominal = generate_oscillators(n, 10.0, seed=1)
    calib = generate_oscillators(n, 10.0, seed=5)
    test = Episodes.concat([generate_oscillators(n // 2, 10.0, seed=2),
                            generate_oscillators(n // 2, 10.0, "all", seed=3)])
    return nominal, calib, test, "synthetic coupled oscillators"


def _sim_data(out: Path, quick: bool):
    from rapt.sim.demo_data import demo_datasets  # provided by the simulation package

    return demo_datasets(out, quick=quick)


def run_demo(out: Path, synthetic: bool = False, quick: bool = False,
             target_per_hour: float = 0.1) -> dict:
    """Run the whole pipeline and print a results table; returns the metrics."""
    from rapt.calibrate import GateConfig
    from rapt.data import split_episodes
    from rapt.evaluate.report import evaluate
    from rapt.model import parameter_count, preset
    from rapt.monitor.calibrate import calibrate_checkpoint
    from rapt.train.config import TrainConfig
    from rapt.train.trainer import train_model

    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    if synthetic:
        nominal, calib, test, name = _synthetic_data(out, quick)
    else:
        try:
            nominal, calib, test, name = _sim_data(out, quick)
        except ImportError as exc:
            console.print(f"[yellow]G1 simulator unavailable ({exc}); running the synthetic system. "
                          "Install it with 'make assets'.[/]")
            nominal, calib, test, name = _synthetic_data(out, quick)
    console.print(f"[bold]{name}[/]: {len(nominal)} nominal episodes for training, {len(calib)} "
                  f"for calibration ({calib.n_steps * calib.dt / 60:.0f} min), {len(test)} test "
                  f"episodes ({int(test.labels.sum())} faulted)")
    nominal.save(out / "nominal.npz")
    calib.save(out / "calib.npz")
    test.save(out / "test.npz")
    split = split_episodes(nominal, (0.8, 0.15, 0.05), seed=0)
    objective = "forward_dynamics" if nominal.actions is not None else "reconstruction"
    model = preset("tiny" if quick else "cpu", nominal.obs_dim, nominal.action_dim, objective=objective)
    cfg = TrainConfig(max_updates=300 if quick else 2000, eval_every=100, patience=6)
    console.print(f"training {objective} model ({parameter_count(model):,} parameters)")
    ckpt = train_model(split.train, split.val, model, cfg, out_dir=out / "checkpoint")
    ckpt, cal = calibrate_checkpoint(ckpt, calib, GateConfig(target_per_hour=target_per_hour))
    ckpt.save(out / "checkpoint")
    for line in calibration_lines(cal):
        console.print(line)
    result = evaluate(ckpt, test)
    console.print(metrics_table(result, f"rapt-monitor on {name}"))
    dep, held = result["deployment"], cal.report.held_out
    console.print(
        f"[bold]operating point[/]: promised {target_per_hour:g} false alarms/h "
        f"(calibration hold-out bound {held.upper_bound if held else float('nan'):.2f}/h); "
        f"seen on the test walks: {dep['false_alarm_events']} in {dep['nominal_hours']:.2f} h of "
        f"nominal walking ({cal.config.confidence:.0%} bound {dep['false_alarms_per_hour_upper']:.2f}/h), "
        f"{dep['caught_after_onset']:.0%} of faulted walks caught after the onset"
    )
    (out / "metrics.json").write_text(dump_json({**result, "calibration": cal.report.to_dict()}))
    console.print(f"done in {time.time() - t0:.0f} s; checkpoint {out / 'checkpoint'}, "
                  f"metrics {out / 'metrics.json'}")
    return result
