"""How well the trained model generalises: training against validation NLL, and the warning.

Both NLLs are measured the same way, on whole episodes run from a zero state as deployed, with
the best (restored) weights and no input noise, in nats per dimension per step. The gap
``val - train`` is what the model learnt about its own training episodes that does not carry to
new ones. Torch-free, so the CLI and ``rapt info`` can read it from a checkpoint.
"""

from __future__ import annotations

import math
from typing import Any

OVERFIT_GAP_NATS = 1.0
"""Validation NLL this far above the training NLL (nats per dimension per step) is warned about.

Measured (docs/core.md, "Regularisation on minutes of data"): on 1.8 min of the Husky log the
models ended 0.54-1.00 nats apart, on the synthetic system (a single 10-s validation episode)
0.57-1.27; a teleoperated arm's memorising model ended 5.7 apart. One nat per dimension is a
held-out likelihood e times lower on every channel at every step: the score scale the gates
calibrate on is then set by chance features of a few minutes of data."""


def _minutes(steps: int, dt: float) -> str:
    m = steps * dt / 60.0
    return f"{m:.1f} min" if m >= 0.95 else f"{steps * dt:.0f} s"


WORST_DIMS = 3
"""Dimensions with the largest gap named in the report."""


def fit_report(train_nll: float, val_nll: float, train_steps: int, dt: float,
               parameters: int, values: int, dims=None) -> dict[str, Any]:  # fmt: skip
    """The fit record stored in the checkpoint's training entry (``train_config["fit"]``).

    ``values`` is the number of training numbers (steps x observation dimensions), set against
    ``parameters``. ``dims`` (names, per-dimension training NLL, per-dimension validation NLL)
    adds the dimensions with the largest gap: a few channels that barely moved in training can
    carry the whole gap. A ``warning`` is present when the gap exceeds :data:`OVERFIT_GAP_NATS`.
    """
    gap = val_nll - train_nll
    worst: list[dict[str, Any]] = []
    if dims is not None:
        names, tr, va = dims
        d_gap = [float(v - t) for t, v in zip(tr, va)]
        order = sorted(range(len(names)), key=lambda i: -d_gap[i] if math.isfinite(d_gap[i]) else -math.inf)
        worst = [{"name": names[i], "train_nll": float(tr[i]), "val_nll": float(va[i]),
                  "gap_nats": d_gap[i]} for i in order[:WORST_DIMS]]  # fmt: skip
    rep: dict[str, Any] = {
        "train_nll": train_nll,
        "val_nll": val_nll,
        "gap_nats": gap,
        "gap_threshold_nats": OVERFIT_GAP_NATS,
        "train_minutes": train_steps * dt / 60.0,
        "parameters": parameters,
        "train_values": values,
    }
    if worst:
        rep["largest_gaps"] = worst
    if not math.isfinite(gap) or gap > OVERFIT_GAP_NATS:
        rep["warning"] = (
            f"validation NLL {val_nll:.2f} vs training {train_nll:.2f} (gap {gap:.1f} nats per "
            f"dimension per step, above {OVERFIT_GAP_NATS:g}): the model memorised its "
            f"{_minutes(train_steps, dt)} of training data ({parameters:,} parameters for "
            f"{values:,} training values) and will flag new nominal data; record more nominal "
            "data, or train a smaller model (--preset micro, tiny or small; the default, auto, "
            "picks one by validation)"
        )
        if worst:
            rep["warning"] += "; largest gaps: " + ", ".join(
                f"{w['name']} (training {w['train_nll']:.1f}, validation {w['val_nll']:.1f})"
                for w in worst)  # fmt: skip
    return rep


STILL_LEARNING_NATS = 0.05
"""Validation NLL that fell by more than this (nats per dimension per step) over the last
quarter of the updates, in a run that used all of them, is reported as a model still learning.

Measured (docs/bench.md, "Design probe after run 8"): the dance monitor of the benchmark, 1500
updates on 28 minutes of dancing, fell 0.11-0.13 over its last quarter (two training seeds).
Trained to 6000 updates its validation NLL went from -0.35 to -0.80 (and was still falling, by
0.11-0.16); on the dev sets it raised 2 false alarms in 2 hours of nominal dancing instead of 4,
catching 80.1 % of faulted dances instead of 78.4 % (means of the two seeds). The walking
monitor, still falling by 0.09 at its 2000 updates, caught fewer faulted walks at 6000 (76.7 %
against 84.7 %, one seed): a closer fit is not always a better detector, so the note says what
it sees and leaves the choice to a measurement."""


def learning_report(history: list[dict[str, Any]], max_updates: int,
                    stopped_early: bool) -> dict[str, Any] | None:  # fmt: skip
    """How much validation NLL fell over the last quarter of the updates: ``None`` when there are
    fewer than two evaluations there; a ``note`` when training used every update (no early
    stop) and the fall exceeds :data:`STILL_LEARNING_NATS`: the model has not converged."""
    start = 0.75 * max_updates
    tail = [h for h in history if h["update"] >= start and math.isfinite(h["val_nll"])]
    before = [h for h in history if h["update"] < start and math.isfinite(h["val_nll"])]
    if len(tail) < 2 or not before:
        return None
    first = before[-1]
    best = min(h["val_nll"] for h in tail)
    fall = first["val_nll"] - best
    rep: dict[str, Any] = {"from_update": int(first["update"]), "to_update": int(tail[-1]["update"]),
                           "val_nll_fall": float(fall), "threshold_nats": STILL_LEARNING_NATS}
    if not stopped_early and fall > STILL_LEARNING_NATS:
        rep["note"] = (
            f"validation NLL was still falling when training ended: {first['val_nll']:.2f} at "
            f"update {first['update']}, {best:.2f} by update {tail[-1]['update']} (a fall of "
            f"{fall:.2f} nats per dimension per step, above {STILL_LEARNING_NATS:g}); the model "
            f"has not converged. A longer run (--max-updates {2 * max_updates}) fits nominal data "
            "more closely, which can catch more faults or fewer: compare the two on faulted data "
            "(rapt evaluate)"
        )
    return rep
