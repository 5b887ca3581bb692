"""``rapt bench``: collect (or reuse) data, train, calibrate and evaluate every detector, report."""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

from rapt.bench.config import BenchConfig
from rapt.bench.protocols import detector_entries, protocol_a_seed, protocol_b
from rapt.bench.scoring import summarize

SCHEMA = "rapt-bench/1"


def machine() -> dict[str, Any]:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        import torch

        threads = torch.get_num_threads()
    except ImportError:
        threads = 0
    return {"cpu": cpu, "cores": os.cpu_count(), "python": sys.version.split()[0],
            "platform": platform.platform(), "torch_threads": threads}  # fmt: skip


def _clean(x: Any) -> Any:
    """Strict JSON: NaN and infinities become null."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x


def _write_json(path: Path, results: dict[str, Any]) -> None:
    from rapt._atomic import atomic_path

    with atomic_path(path) as tmp:
        Path(tmp).write_text(json.dumps(_clean(results), indent=1, allow_nan=False))


def run_bench(cfg: BenchConfig, out: Path, command: str = "", log=print) -> dict[str, Any]:
    """Run Protocol A for every seed (then Protocol B with the first seed's detectors).

    ``out/results.json`` is rewritten after each seed with ``"complete": false`` until the whole
    run has finished, so an interrupted run is never mistaken for a finished one; collected
    data is cached in ``out/data`` and reused by later runs with the same sizes.
    """
    out.mkdir(parents=True, exist_ok=True)
    cache = out / "data"
    t_start = time.time()
    results: dict[str, Any] = {
        "schema": SCHEMA, "complete": False, "task": cfg.task, "policy": cfg.policy,
        "quick": cfg.extra.get("quick", False), "seeds": list(cfg.seeds), "config": cfg.to_dict(),
        "machine": machine(), "command": command,
        "started": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
    }  # fmt: skip
    runs, examples, first_fitted, sizes = [], [], None, None
    for seed in cfg.seeds:
        res = protocol_a_seed(cfg, seed, cache, log)
        runs += res["runs"]
        if first_fitted is None:
            first_fitted, examples, sizes = res["fitted"], res["examples"], res["sizes"]
        results["protocol_a"] = {
            "setup": {
                **sizes,
                "episode_s": cfg.episode_s,
                "test_episode_s": cfg.test_episode_s,
                "fpr": cfg.fpr,
                "resolution": 1.0 / sizes["test_nominal"],
                "preset": cfg.preset,
                "max_updates": cfg.max_updates,
            },  # fmt: skip
            "detectors": detector_entries(cfg),
            "runs": runs,
            "summary": summarize(runs),
            "examples": examples,
        }
        results["wall_s"] = time.time() - t_start
        _write_json(out / "results.json", results)
    if cfg.protocol_b and first_fitted is not None:
        results["protocol_b"] = protocol_b(cfg, first_fitted, cache, log)
    results["wall_s"] = time.time() - t_start
    results["complete"] = True
    _write_json(out / "results.json", results)
    try:
        from rapt.bench.report import write_report

        results["files"] = {k: str(v) for k, v in write_report(results, out).items()}
    except ImportError as exc:  # the report needs matplotlib (the report extra)
        log(
            f"report skipped ({exc}); install 'rapt-monitor[report]' and run "
            f"'rapt bench report {out / 'results.json'}'"
        )
    return results
