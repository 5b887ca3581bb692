"""The benchmark's one typed configuration: data sizes, detectors and training budgets."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any

from rapt.errors import ConfigError

RAPT_DETECTORS = ("rapt_fd", "rapt_recon")
BASELINES = ("iforest", "deepsvdd", "lstm_vae", "patchad")
DETECTORS = RAPT_DETECTORS + BASELINES
VARIANTS = ("model_only", "hybrid")
LABELS = {
    "rapt_fd": "RAPT (dynamics)",
    "rapt_recon": "RAPT (reconstruction)",
    "iforest": "Isolation Forest",
    "deepsvdd": "Deep SVDD",
    "lstm_vae": "LSTM-VAE",
    "patchad": "PatchAD",
}


@dataclass(frozen=True)
class BenchConfig:
    """Protocol A (simulation) and Protocol B (shifted deployment domain) sizes and budgets.

    Per seed: ``train_episodes`` nominal episodes of ``episode_s`` (a ``val_fraction`` of them
    for early stopping), ``calib_episodes`` separate nominal episodes for the thresholds, and a
    test set of ``test_nominal`` nominal and ``test_faulted`` faulted episodes of ``test_episode_s``
    (faults spread evenly over the 15 categories, random onsets and severities).
    """

    task: str = "velocity"
    policy: str = "ppo"
    seeds: tuple[int, ...] = (0, 1, 2)
    detectors: tuple[str, ...] = DETECTORS
    train_episodes: int = 80
    val_fraction: float = 0.15
    calib_episodes: int = 40
    episode_s: float = 20.0
    test_nominal: int = 400
    test_faulted: int = 405
    test_episode_s: float = 10.0
    fpr: float = 0.005
    """Episode false-positive rate of the Safety Score."""
    preset: str = "cpu"
    """RAPT network size (paper, cpu or tiny)."""
    max_updates: int = 2000
    """RAPT optimiser updates (upper bound; early stopping may end sooner)."""
    rapt_gates: str = "envelope"
    """RAPT's calibration: ``envelope`` (the paper's max + k sigma, comparable with the
    baselines' shared gate) or ``per_hour`` (tail models and CUSUM for ``target_per_hour``)."""
    target_per_hour: float = 0.1
    """False alarms per hour for ``rapt_gates="per_hour"``."""
    quick_baselines: bool = False
    """Baselines with their small ``quick()`` budgets."""
    latency_steps: int = 2000
    """Streamed steps timed per detector (after 50 warm-up steps)."""
    examples: int = 4
    """Faulted test episodes whose risk traces are kept for the report (seed 0)."""
    protocol_b: bool = True
    deploy_calib_runs: int = 3
    deploy_calib_s: float = 60.0
    deploy_nominal_minutes: tuple[float, ...] = (1.0, 2.0, 4.0, 10.0)
    deploy_nominal_runs: int = 3
    """Nominal runs per duration in the shifted domain."""
    deploy_faulted_per_category: int = 2
    deploy_faulted_s: float = 20.0
    workers: int = 2
    backend: str = "local"
    address: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.rapt_gates not in ("envelope", "per_hour"):
            raise ConfigError(f"rapt_gates={self.rapt_gates!r}; choose envelope or per_hour")
        unknown = [d for d in self.detectors if d not in DETECTORS]
        if unknown:
            raise ConfigError(f"unknown detectors {unknown}; choose from {list(DETECTORS)}")
        if not self.seeds:
            raise ConfigError("seeds is empty; give at least one seed, e.g. --seeds 1")
        for name in ("train_episodes", "calib_episodes", "test_nominal", "test_faulted", "workers"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name}={getattr(self, name)}; must be >= 1")
        if self.train_episodes < 3:
            raise ConfigError("train_episodes must be at least 3 (train and validation split)")
        if self.backend not in ("local", "ray"):
            raise ConfigError(f"backend={self.backend!r}; choose 'local' or 'ray'")

    @staticmethod
    def quick(**overrides: Any) -> BenchConfig:
        """A small run (one seed, short episodes, small models): minutes on 2 cores."""
        base = dict(
            seeds=(0,), train_episodes=24, calib_episodes=12, episode_s=10.0,
            test_nominal=30, test_faulted=30, test_episode_s=8.0, preset="tiny",
            max_updates=300, quick_baselines=True, latency_steps=500, examples=3,
            deploy_calib_runs=3, deploy_calib_s=20.0, deploy_nominal_minutes=(0.5, 1.0),
            deploy_nominal_runs=2, deploy_faulted_per_category=1, deploy_faulted_s=8.0,
        )  # fmt: skip
        base.update(overrides)
        return BenchConfig(**base)

    def with_(self, **changes: Any) -> BenchConfig:
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @property
    def resolution(self) -> float:
        return 1.0 / self.test_nominal
