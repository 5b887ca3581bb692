"""Data for the main job (``rapt demo``): G1 walking with the PPO policy, nominal and faulted."""

from __future__ import annotations

from pathlib import Path

from rapt.data import Episodes
from rapt.sim.assets import assets_available, install_hint
from rapt.sim.collect import collect
from rapt.sim.faults import FAULTS


def demo_datasets(
    out: Path, quick: bool = False, workers: int = 2
) -> tuple[Episodes, Episodes, Episodes, str]:
    """Collect (or reuse from ``out``) the demo's G1 walking sets: nominal training walks, nominal
    calibration walks, and a test set of nominal and faulted walks (3 per fault category).

    Full: 80 training walks and 200 calibration walks of 20 s (1.1 hours: the per-hour operating
    point is fitted on 70 % of it and checked on the rest), 60 nominal (20 minutes) and 45 faulted
    test walks of 20 s. Quick: a few 8 s walks. Every set has its own base seed.
    """
    if not assets_available():
        raise ImportError(f"G1 assets are not installed: {install_hint()}")
    n_nom, n_cal, n_test_nom, per_fault, seconds = (12, 12, 6, 1, 8.0) if quick else (80, 200, 60, 3, 20.0)
    tag = f"{n_nom}-{n_cal}x{seconds:g}s"
    keys = ("nominal", "calib", "test_nominal", "test_faulted")
    paths = {k: out / f"g1_{k}_{tag}.npz" for k in keys}
    plans = {
        "nominal": dict(episodes=n_nom, faults="none", seed=1000),
        "calib": dict(episodes=n_cal, faults="none", seed=1500),
        "test_nominal": dict(episodes=n_test_nom, faults="none", seed=2000),
        "test_faulted": dict(episodes=per_fault * len(FAULTS), faults="all", seed=3000),
    }
    sets = {}
    for key, plan in plans.items():
        if paths[key].exists():
            sets[key] = Episodes.load(paths[key])
            continue
        sets[key] = collect(task="velocity", policy="ppo", seconds=seconds, workers=workers, **plan)
        sets[key].save(paths[key])
    test = Episodes.concat([sets["test_nominal"], sets["test_faulted"]])
    return sets["nominal"], sets["calib"], test, "Unitree G1 walking (PPO policy, MuJoCo)"
