"""The paper's design study (section 5.2): a Taguchi L12 orthogonal array over six design factors.

Each of the 12 rows of the array fixes every factor at one of two levels; every row is trained
and evaluated with several seeds, and the main effect of a factor is the mean metric at its
first (paper) level minus the mean at its second level. The array is orthogonal: every pair of
factors sees each combination of levels in exactly 3 rows, so main effects are not confounded
with one another (interactions are, which is the price of 12 runs instead of 64).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rapt.errors import ConfigError

# The 12-run Plackett-Burman array (the L12): cyclic shifts of one generator row plus a row of -1.
_GENERATOR = (1, 1, -1, 1, 1, 1, -1, -1, -1, 1, -1)


def l12() -> np.ndarray:
    """(12, 11) array of +1 / -1; any six columns form the design."""
    rows = [np.roll(_GENERATOR, k) for k in range(11)] + [np.full(11, -1)]
    return np.array(rows, dtype=int)


@dataclass(frozen=True)
class Factor:
    key: str
    label: str
    levels: tuple[str, str]
    """(level at +1, the paper's design; level at -1)."""


FACTORS = (
    Factor("aggregation", "Per-dimension max vs. global mean", ("per-dim max", "global mean")),
    Factor("loss", "Probabilistic NLL vs. squared error", ("NLL", "squared error")),
    Factor("recurrence", "GRU recurrence vs. none", ("GRU", "none")),
    Factor("compression", "Low vs. high latent compression", ("low (0.25)", "high (0.75)")),
    Factor("residual", "Residual connections vs. none", ("residual", "none")),
    Factor("objective", "Forward dynamics vs. reconstruction", ("dynamics", "reconstruction")),
)


def design() -> list[dict[str, int]]:
    """The 12 runs: factor key -> +1 / -1 (columns 0..5 of the L12)."""
    a = l12()[:, : len(FACTORS)]
    return [{f.key: int(a[r, j]) for j, f in enumerate(FACTORS)} for r in range(a.shape[0])]


@dataclass(frozen=True)
class AblationConfig:
    """Sizes of one ablation study. ``reduced`` fits a laptop; ``full`` is for a cluster."""

    task: str = "velocity"
    seeds: tuple[int, ...] = (0, 1, 2)
    preset: str = "tiny"
    max_updates: int = 1000
    data_seed: int = 0
    """Benchmark seed whose Protocol A data (train, calibration, test) every run uses."""
    bench: dict[str, Any] = field(default_factory=dict)
    """Overrides of :class:`rapt.bench.config.BenchConfig` (data sizes)."""

    @staticmethod
    def reduced(**kw: Any) -> AblationConfig:
        from rapt.bench.config import BenchConfig

        q = BenchConfig.quick()
        sizes = dict(train_episodes=40, calib_episodes=20, episode_s=q.episode_s,
                     test_nominal=60, test_faulted=60, test_episode_s=q.test_episode_s)  # fmt: skip
        return AblationConfig(**{"bench": sizes, **kw})

    @staticmethod
    def full(**kw: Any) -> AblationConfig:
        return AblationConfig(
            **{"seeds": (0, 1, 2, 3), "preset": "paper", "max_updates": 3000, **kw}
        )


def model_and_gates(levels: dict[str, int], preset_name: str, obs_dim: int, action_dim: int):
    """ModelConfig and GateConfig of one design row (+1 = the paper's choice)."""
    from rapt.calibrate.gates import GateConfig
    from rapt.model import preset

    model = preset(
        preset_name, obs_dim, action_dim,
        objective="forward_dynamics" if levels["objective"] > 0 else "reconstruction",
        probabilistic=levels["loss"] > 0,
        recurrent=levels["recurrence"] > 0,
        latent_compression=0.25 if levels["compression"] > 0 else 0.75,
        residual=levels["residual"] > 0,
    )  # fmt: skip
    gates = GateConfig(use_local=levels["aggregation"] > 0, use_range=False)
    return model, gates


def run_one(task: dict[str, Any]) -> dict[str, Any]:
    """Train, calibrate and evaluate one (row, seed); a pure function of its arguments."""
    from rapt.data import Episodes
    from rapt.evaluate.report import evaluate
    from rapt.monitor.calibrate import calibrate_checkpoint
    from rapt.train.config import TrainConfig
    from rapt.train.trainer import train_model

    t0 = time.perf_counter()
    d = {k: Episodes.load(v) for k, v in task["data"].items()}
    model, gates = model_and_gates(task["levels"], task["preset"], d["train"].obs_dim,
                                   d["train"].action_dim)  # fmt: skip
    tcfg = TrainConfig(max_updates=task["max_updates"], eval_every=100, patience=6,
                       seed=task["seed"], threads=1)  # fmt: skip
    ckpt = train_model(d["train"], d["val"], model, tcfg, progress=False)
    ckpt, _ = calibrate_checkpoint(ckpt, d["calib"], gates)
    m = evaluate(ckpt, d["test"])
    return {"row": task["row"], "seed": task["seed"], "levels": task["levels"],
            "safety_score": m["safety_score"]["tpr"], "episode_auroc": m["episode_auroc"],
            "step_auroc": m["step_auroc"], "seconds": time.perf_counter() - t0}  # fmt: skip


def main_effects(runs: list[dict[str, Any]], metric: str) -> dict[str, dict[str, float]]:
    """Per factor: mean at each level, effect (+1 minus -1) and its standard error over seeds."""
    out = {}
    seeds = sorted({r["seed"] for r in runs})
    for f in FACTORS:
        hi = [r[metric] for r in runs if r["levels"][f.key] > 0]
        lo = [r[metric] for r in runs if r["levels"][f.key] < 0]
        per_seed = [np.mean([r[metric] for r in runs if r["seed"] == s and r["levels"][f.key] > 0])
                    - np.mean([r[metric] for r in runs if r["seed"] == s and r["levels"][f.key] < 0])
                    for s in seeds]  # fmt: skip
        se = (
            float(np.std(per_seed, ddof=1) / np.sqrt(len(per_seed)))
            if len(per_seed) > 1
            else float("nan")
        )
        out[f.key] = {"plus": float(np.mean(hi)), "minus": float(np.mean(lo)),
                      "effect": float(np.mean(hi) - np.mean(lo)), "stderr": se}  # fmt: skip
    return out


def run_ablation(cfg: AblationConfig, out: Path, backend: str = "local", workers: int = 2,
                 address: str | None = None, log=print) -> dict[str, Any]:  # fmt: skip
    """Collect (or reuse) the data, run 12 x seeds trainings as tasks, write the effects."""
    from rapt.bench.config import BenchConfig
    from rapt.bench.data import load_or_collect, protocol_a_plans
    from rapt.bench.protocols import _split_train_val
    from rapt.data import Episodes
    from rapt.distributed import run_tasks

    if not cfg.seeds:
        raise ConfigError("seeds is empty; give at least one seed")
    t_start = time.time()
    bcfg = BenchConfig(task=cfg.task, seeds=(cfg.data_seed,), workers=workers, backend=backend,
                       address=address, **cfg.bench)  # fmt: skip
    cache = out / "data"
    sets = {
        k: load_or_collect(p, bcfg, cache, log)
        for k, p in protocol_a_plans(bcfg, cfg.data_seed).items()
    }
    train, val = _split_train_val(sets["nominal"], bcfg.val_fraction, cfg.data_seed)
    test = Episodes.concat([sets["test_nominal"], sets["test_faulted"]])
    paths = {}
    for name, eps in (("train", train), ("val", val), ("calib", sets["calib"]), ("test", test)):
        paths[name] = str(eps.save(cache / f"ablation_{name}.npz"))
    tasks = [{"row": r, "seed": s, "levels": lv, "preset": cfg.preset, "max_updates": cfg.max_updates,
              "data": paths} for r, lv in enumerate(design()) for s in cfg.seeds]  # fmt: skip
    log(
        f"ablation: {len(tasks)} trainings ({len(design())} L12 rows x {len(cfg.seeds)} seeds), "
        f"backend {backend}"
    )
    runs = run_tasks(run_one, tasks, backend=backend, workers=workers, address=address,
                     label="ablation")  # fmt: skip
    results = {
        "schema": "rapt-ablation/1", "config": {**cfg.__dict__, "seeds": list(cfg.seeds)},
        "factors": [f.__dict__ for f in FACTORS], "design": design(), "runs": runs,
        "effects": {m: main_effects(runs, m) for m in ("safety_score", "episode_auroc")},
        "wall_s": time.time() - t_start,
    }  # fmt: skip
    from rapt.bench.run import _write_json

    _write_json(out / "ablation.json", results)
    (out / "ablation.md").write_text(effects_markdown(results))
    try:
        _effects_figure(results, out / "ablation_effects.png")
    except ImportError:
        log("figure skipped: install 'rapt-monitor[report]' for matplotlib")
    return results


def effects_markdown(results: dict[str, Any]) -> str:
    eff = results["effects"]
    lines = ["| factor: paper level vs. alternative | Safety Score effect | Episode AUROC effect |",
             "|---|---|---|"]  # fmt: skip
    for f in FACTORS:
        s, a = eff["safety_score"][f.key], eff["episode_auroc"][f.key]
        lines.append(f"| {f.key}: {f.levels[0]} vs. {f.levels[1]} | {s['effect']:+.3f} ± "
                     f"{s['stderr']:.3f} | {a['effect']:+.3f} ± {a['stderr']:.3f} |")  # fmt: skip
    c = results["config"]
    lines += ["", f"{len(results['runs'])} runs ({len(results['design'])} L12 rows x "
              f"{len(c['seeds'])} seeds), preset {c['preset']}, {c['max_updates']} updates, "
              f"{results['wall_s']:.0f} s. Effect = mean at the paper's level minus mean at the "
              "alternative; ± is the standard error over seeds."]  # fmt: skip
    return "\n".join(lines) + "\n"


def _effects_figure(results: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    ys = np.arange(len(FACTORS))
    for ax, metric, title in zip(
        axes, ("safety_score", "episode_auroc"), ("Safety Score", "Episode AUROC")
    ):
        e = [results["effects"][metric][f.key] for f in FACTORS]
        ax.barh(ys, [x["effect"] for x in e], xerr=[np.nan_to_num(x["stderr"]) for x in e],
                color=["#2a7" if x["effect"] >= 0 else "#c44" for x in e])  # fmt: skip
        ax.axvline(0, color="k", lw=0.8)
        ax.set_title(f"main effect on {title}")
        ax.set_xlabel("paper level minus alternative")
    axes[0].set_yticks(ys, [f.label for f in FACTORS])
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
