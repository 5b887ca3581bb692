"""Data for the main job (``rapt demo``): G1 walking with the PPO policy, nominal and faulted."""

from __future__ import annotations

from pathlib import Path

from rapt.data import Episodes
from rapt.sim.assets import assets_available, install_hint
from rapt.sim.collect import collect
from rapt.sim.faults import FAULTS


def demo_datasets(out: Path, quick: bool = False, workers: int = 2) -> tuple[Episodes, Episodes, str]:
    """Collect (or reuse from ``out``) nominal training walks and a half-faulted test set.

    Full: 96 nominal walks of 20 s for training, validation and calibration (the per-dimension
    gates need many calibration steps); 30 nominal and 45 faulted walks (3 per fault category,
    random onsets) of 20 s for testing. Quick: a few 8 s walks.
    """
    if not assets_available():
        raise ImportError(f"G1 assets are not installed: {install_hint()}")
    n_nom, n_test_nom, per_fault, seconds = (12, 6, 1, 8.0) if quick else (96, 30, 3, 20.0)
    tag = f"{n_nom}x{seconds:g}s"
    paths = {k: out / f"g1_{k}_{tag}.npz" for k in ("nominal", "test_nominal", "test_faulted")}
    plans = {
        "nominal": dict(episodes=n_nom, faults="none", seed=1000),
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
    return sets["nominal"], test, "Unitree G1 walking (PPO policy, MuJoCo)"
