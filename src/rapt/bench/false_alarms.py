"""``rapt bench false-alarms``: false alarms per hour on long nominal runs, and the faults caught.

Episode-level scores say how well a detector ranks; a robot team lives by the operating point:
how often the monitor raises a false alarm per hour of nominal operation, and which faults it
still catches there. This study measures exactly that, on G1 sets never used for training or
calibration, for each gate configuration:

* ``envelope``: the paper's max + k sigma rule (observed ranges);
* ``tail``: per-hour tail models, single-step gates only;
* ``tail+cusum``: per-hour tail models and the CUSUM evidence gate (the default);

each with the range gate on the declared channel envelope (joint limits, command ranges) or on
observed ranges. Protocol B deploys the same monitor on two other robots after 3 and 10 minutes of
deployment adaptation: the shifted domain (:func:`rapt.sim.randomize.shifted_domain`) and the mjlab
G1 model (``robot_model="mjlab"``, the model-to-model gap).

Every set has its own base seed; the ``dev`` sets are the ones design decisions were made on,
the ``test`` sets are scored once at the end. ``results.json`` and ``results.md`` are written to
the output directory.
"""

from __future__ import annotations

import json
import time
import weakref
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from rapt.calibrate.gates import GateConfig
from rapt.calibrate.online import OnlineConfig
from rapt.data import Episodes

TASK_SEEDS = {"velocity": 51_000, "dance": 53_000}
"""Base seeds of the development sets; the held-out test sets use base + 8,000."""


@dataclass(frozen=True)
class StudyConfig:
    """Sizes of the study (episodes of ``seconds``)."""

    task: str = "velocity"
    policy: str = "ppo"
    seconds: float = 20.0
    train: int = 160
    calib: int = 300
    dev_nominal: int = 100
    dev_faulted: int = 150
    test_nominal: int = 1800
    """1,800 walks of 20 s: 10 hours of nominal operation."""
    test_faulted: int = 400
    shifted_deploy: int = 30
    """Deployment calibration runs of each Protocol B domain (30 x 20 s = 10 minutes); the
    ``shifted_*`` sizes apply to every domain in :attr:`protocol_b_domains`."""
    shifted_nominal: int = 180
    shifted_faulted: int = 150
    preset: str = "cpu"
    max_updates: int = 2000
    target_per_hour: float = 0.1
    workers: int = 2
    protocol_b: bool = True
    """Also deploy on the Protocol B domains (velocity task)."""
    protocol_b_domains: tuple[str, ...] = ("shifted", "mjlab")
    """Deployment domains of Protocol B (see :data:`DOMAINS`)."""


DOMAINS: dict[str, dict[str, Any]] = {
    "shifted": {"shifted": True},
    "mjlab": {"robot_model": "mjlab"},
}
"""Protocol B deployment domains: extra collect() settings of each."""
DOMAIN_SEED_OFFSET = {"shifted": 11, "mjlab": 21}
SPLIT_OFFSET = {"dev": 0, "test": 8_000, "test2": 8_100, "test3": 8_200, "test4": 8_300,
                "test5": 8_400, "test6": 8_500, "test7": 8_600, "test8": 8_700,
                "test9": 8_800}
"""Seed offsets of the splits. ``test`` to ``test9`` are held-out sets, each scored once
after the change it was made for (see docs/bench.md)."""


def plans(cfg: StudyConfig, split: str) -> dict[str, dict[str, Any]]:
    """The sets of ``split``: name -> collect() keyword arguments. ``dev``: the design sets;
    ``test`` to ``test9``: held-out sets with fresh seeds, one for each change measured
    after the previous held-out run."""
    if split not in SPLIT_OFFSET:
        from rapt.errors import ConfigError

        raise ConfigError(f"split {split!r}; choose one of {', '.join(SPLIT_OFFSET)}")
    base = TASK_SEEDS[cfg.task] + SPLIT_OFFSET[split]
    common = {"task": cfg.task, "policy": cfg.policy, "seconds": cfg.seconds}
    out: dict[str, dict[str, Any]] = {}
    for domain in cfg.protocol_b_domains if cfg.protocol_b else ():
        extra, off = DOMAINS[domain], DOMAIN_SEED_OFFSET[domain]
        out[f"{domain}_deploy"] = dict(episodes=cfg.shifted_deploy, faults="none", seed=base + off,
                                       **extra)
        out[f"{domain}_nominal"] = dict(episodes=cfg.shifted_nominal if split != "dev" else 60,
                                        faults="none", seed=base + off + 1, **extra)
        out[f"{domain}_faulted"] = dict(episodes=cfg.shifted_faulted if split != "dev" else 75,
                                        faults="all", seed=base + off + 2, **extra)
    if split == "dev":
        out.update(
            train=dict(episodes=cfg.train, faults="none", seed=base + 1),
            calib=dict(episodes=cfg.calib, faults="none", seed=base + 2),
            nominal=dict(episodes=cfg.dev_nominal, faults="none", seed=base + 3),
            faulted=dict(episodes=cfg.dev_faulted, faults="all", seed=base + 4),
        )
    else:
        out.update(
            nominal=dict(episodes=cfg.test_nominal, faults="none", seed=base + 1),
            faulted=dict(episodes=cfg.test_faulted, faults="all", seed=base + 2),
        )
    return {k: {**common, **v} for k, v in out.items()}


def load_set(name: str, plan: dict[str, Any], cache: Path, workers: int, log=print) -> Episodes:
    """A set from ``cache``, collected first when missing."""
    shifted = plan.get("shifted", False)
    domain = "shifted" if shifted else plan.get("robot_model", "sim").replace("holosoma", "sim")
    fname = (f"{plan['task']}_{plan['policy']}_{domain}_{name}_"
             f"s{plan['seed']}_{plan['episodes']}x{plan['seconds']:g}s.npz")  # fmt: skip
    path = cache / fname
    if path.exists():
        return Episodes.load(path)
    from rapt.sim.collect import collect
    from rapt.sim.randomize import shifted_domain

    log(f"collecting {plan['episodes']} x {plan['seconds']:g} s {name}")
    kw = {k: v for k, v in plan.items() if k != "shifted"}
    eps = collect(**kw, workers=workers, progress=False,
                  randomization=shifted_domain(plan["task"]) if shifted else None)  # fmt: skip
    cache.mkdir(parents=True, exist_ok=True)
    eps.save(path)
    return eps


VARIANTS: dict[str, tuple[GateConfig, bool]] = {
    "envelope, observed range": (GateConfig(mode="envelope"), False),
    "envelope, declared envelope": (GateConfig(mode="envelope"), True),
    "tail, observed range": (GateConfig(use_cusum=False), False),
    "tail, declared envelope": (GateConfig(use_cusum=False), True),
    "tail+cusum, observed range": (GateConfig(), False),
    "tail+cusum, declared envelope": (GateConfig(), True),
}
"""Gate ablation: (config, range gate on the declared envelope)."""
DEFAULT_VARIANT = "tail+cusum, declared envelope"


FALL_WINDOW_S = 3.0
"""An alarm on a nominal run that starts at most this long before the robot falls is an alarm
before a fall, not a false alarm, in the ``standing`` figures (the raw figures count it)."""


def with_falls(metrics: dict[str, Any], streams: list, episodes: Episodes,
               config: GateConfig) -> dict[str, Any]:  # fmt: skip
    """``metrics`` (of :func:`rapt.evaluate.report.deployment_metrics`) with the nominal runs that
    fell split out: ``nominal_falls``, ``alarms_before_fall`` (events starting within
    :data:`FALL_WINDOW_S` of a fall) and the false-alarm rate without them (``standing_*``).
    Nominal runs fall in simulation too (pushes, the shifted domain's low friction); an alarm
    seconds before such a fall is the monitor doing its job, so both figures are reported."""
    from rapt.calibrate.alarms import event_starts, gap_steps, poisson_upper

    gap = gap_steps(config.event_gap_s, episodes.dt)
    window = int(round(FALL_WINDOW_S / episodes.dt))
    falls = before = events = steps = 0
    for i in range(len(episodes)):
        if episodes.labels[i] != 0:
            continue
        starts = event_starts(np.asarray(streams[i]["risk"]) > 1.0, gap)
        meta = episodes.meta[i]
        steps += len(streams[i]["risk"])
        if meta.get("fell", False):
            falls += 1
            fall = int(meta.get("fall_step", len(streams[i]["risk"])))
            near = [s for s in starts if s >= fall - window]
            before += len(near)
            events += len(starts) - len(near)
        else:
            events += len(starts)
    hours = steps * episodes.dt / 3600.0
    return {**metrics, "nominal_falls": falls, "alarms_before_fall": before,
            "standing_false_alarm_events": events,
            "standing_false_alarms_per_hour": events / hours if hours else None,
            "standing_false_alarms_per_hour_upper":
                poisson_upper(events, hours, config.confidence) if hours else None}  # fmt: skip


_FLAGS: dict[tuple[int, str], tuple[weakref.ref, list[np.ndarray]]] = {}
"""Staleness flags of a set under one fitted guard: every gate variant shares its guard."""


def _flags(eps: Episodes, staleness: dict[str, Any]) -> list[np.ndarray]:
    from rapt.evaluate.report import staleness_flags

    key = (id(eps), json.dumps(staleness, sort_keys=True))
    hit = _FLAGS.get(key)
    if hit is None or hit[0]() is not eps:
        for k in [k for k, (ref, _) in _FLAGS.items() if ref() is None]:
            del _FLAGS[k]  # sets no longer alive
        hit = _FLAGS[key] = (weakref.ref(eps), staleness_flags(eps, staleness))
    return hit[1]


def with_staleness(streams: list[dict[str, np.ndarray]], eps: Episodes,
                   staleness: dict[str, Any] | None) -> list[dict[str, np.ndarray]]:  # fmt: skip
    """``streams`` with the staleness guard the deployed :class:`~rapt.monitor.monitor.Monitor`
    runs by default (``staleness``: the calibration's fitted guard; None: left as they are), see
    :func:`rapt.evaluate.report.with_staleness`."""
    if staleness is None:
        return streams
    from rapt.evaluate.report import with_staleness as fold

    return fold(streams, _flags(eps, staleness))


def _gates_only(streams: list[dict[str, np.ndarray]], eps: Episodes, cal) -> dict[str, Any]:
    """The same row without the staleness guard: false-alarm events and faults caught."""
    from rapt.evaluate.report import deployment_metrics

    gates = [{k: v for k, v in s.items() if k != "staleness"} | {"risk": s.get("gate_risk", s["risk"])}
             for s in streams]  # fmt: skip
    m = deployment_metrics(gates, eps, cal)
    return {"false_alarm_events": m["false_alarm_events"],
            "caught_after_onset": m["caught_after_onset"]}


def _metrics(cal, tr: list, eps: Episodes) -> dict[str, Any]:
    from rapt.evaluate.report import deployment_metrics

    streams = with_staleness(cal.stream(tr), eps, cal.staleness)
    out = with_falls(deployment_metrics(streams, eps, cal), streams, eps, cal.config)
    return {**out, "gates_only": _gates_only(streams, eps, cal)}


def run_variant(ckpt, calib: Episodes, traces: dict[str, tuple[Episodes, list]], cfg: GateConfig,
                declared: bool, target: float) -> dict[str, Any]:  # fmt: skip
    """Calibrate one gate configuration and measure it on every pre-scored set."""
    from rapt.monitor.calibrate import calibrate_checkpoint

    if cfg.mode == "per_hour":
        cfg = replace(cfg, target_per_hour=target)
    ck, cal = calibrate_checkpoint(ckpt, calib, cfg, declared_envelope=declared)
    out: dict[str, Any] = {"calibration": _calibration_summary(cal.report)}
    for name, (eps, tr) in traces.items():
        out[name] = _metrics(cal, tr, eps)
    return out


def _calibration_summary(rep: dict[str, Any]) -> dict[str, Any]:
    keys = ("mode", "n_episodes", "calibration_hours", "holdout_hours", "holdout_alarm_events",
            "achieved_per_hour", "per_hour_upper_bound", "single_step_scale", "cusum_h",
            "tail_validation", "notes", "adaptation")  # fmt: skip
    out = {k: rep[k] for k in keys if k in rep}
    if "adaptation" in out:
        a = out["adaptation"]
        out["adaptation"] = {k: a[k] for k in ("minutes", "inflated_dims", "max_inflation")}
    return out


def protocol_b(ckpt, sets: dict[str, Episodes], traces_of, minutes: tuple[float, ...] = (3.0, 10.0),
               domain: str = "shifted", online=None):  # fmt: skip
    """The default variant deployed on ``domain``: with the simulation calibration, after
    adapting it on the first ``minutes`` of deployment runs, and (``online``, an
    :class:`~rapt.calibrate.online.OnlineConfig`) with guarded online adaptation after the
    longest of them. Row keys: ``nominal``, ``faulted``."""
    from rapt.monitor.calibrate import adapt_checkpoint

    shifted = {k: (sets[f"{domain}_{k}"], traces_of(f"{domain}_{k}")) for k in ("nominal", "faulted")}
    base = ckpt.require_calibration()
    rows = {"no adaptation": {k: _metrics(base, tr, e) for k, (e, tr) in shifted.items()}}
    deploy = sets[f"{domain}_deploy"]
    per_run = deploy.obs[0].shape[0] * deploy.dt / 60.0
    for m in minutes:
        n = max(1, int(round(m / per_run)))
        ck, cal = adapt_checkpoint(ckpt, deploy.select(range(min(n, len(deploy)))))
        row = {k: _metrics(cal, tr, e) for k, (e, tr) in shifted.items()}
        row["adaptation"] = _calibration_summary(cal.report).get("adaptation")
        rows[f"adapted on {m:g} min"] = row
    if online is not None and minutes:
        m = max(minutes)
        n = max(1, int(round(m / per_run)))
        rows[f"adapted on {m:g} min, then online"] = protocol_b_online(
            ckpt, deploy.select(range(min(n, len(deploy)))), shifted, online)
    return rows


def protocol_b_online(ckpt, deploy: Episodes, sets: dict[str, tuple[Episodes, list]],
                      config, order_seed: int = 0) -> dict[str, Any]:  # fmt: skip
    """Guarded online adaptation (:mod:`rapt.calibrate.online`) over the deployment: the
    offline adaptation's data first, then every nominal and faulted run in one seeded random
    order, each scored by the calibration in force when it ran and offered afterwards."""
    from rapt.calibrate.online import OnlineAdaptation
    from rapt.evaluate.report import deployment_metrics
    from rapt.evaluate.report import with_staleness as fold
    from rapt.monitor.calibrate import deployment_traces

    fit_on, _, _, _ = deployment_traces(ckpt, deploy)
    online = OnlineAdaptation(ckpt.require_calibration(), fit_on, config, dt=deploy.dt)
    order = [(k, i) for k in ("nominal", "faulted") for i in range(len(sets[k][1]))]
    order = [order[j] for j in np.random.default_rng(order_seed).permutation(len(order))]
    staleness = online.calibration.staleness  # the simulation's guard: refits keep it
    flags = {k: None if staleness is None else _flags(sets[k][0], staleness) for k in sets}
    streams: dict[str, list] = {k: [None] * len(sets[k][1]) for k in ("nominal", "faulted")}
    taken = {"nominal": 0, "faulted": 0}
    for kind, i in order:
        trace = sets[kind][1][i]
        s = online.calibration.stream([trace])[0]
        if flags[kind] is not None:
            fold([s], [flags[kind][i]])
        streams[kind][i] = s
        taken[kind] += online.offer(trace, s)
    cal = online.calibration
    row: dict[str, Any] = {}
    for kind, (eps, _) in sets.items():
        row[kind] = with_falls(deployment_metrics(streams[kind], eps, cal), streams[kind], eps,
                               cal.config)  # fmt: skip
    row["online"] = {**online.summary(), "accepted_nominal": taken["nominal"],
                     "accepted_faulted": taken["faulted"], "max_cusum": online.cfg.max_cusum,
                     "refit_every": online.cfg.refit_every}  # fmt: skip
    return row


def run_study(out: Path, cfg: StudyConfig, split: str = "dev", log=print) -> dict[str, Any]:
    """Collect (or reuse), train (once, on the dev split's training set), and measure."""
    from rapt.checkpoint import Checkpoint
    from rapt.monitor.calibrate import calibrate_checkpoint
    from rapt.monitor.scorer import Scorer

    out.mkdir(parents=True, exist_ok=True)
    cache = out / "data"
    t0 = time.time()
    dev = plans(cfg, "dev")
    sets = {k: load_set(k, p, cache, cfg.workers, log) for k, p in plans(cfg, split).items()}
    calib = load_set("calib", dev["calib"], cache, cfg.workers, log)
    ck_dir = out / f"checkpoint_{cfg.preset}"
    if ck_dir.exists():
        ckpt = Checkpoint.load(ck_dir)
    else:
        ckpt = _train(load_set("train", dev["train"], cache, cfg.workers, log), cfg)
        ckpt.save(ck_dir)
    scorer = Scorer(ckpt)
    cache_tr: dict[str, list] = {}

    def traces_of(name: str) -> list:
        if name not in cache_tr:
            cache_tr[name] = scorer.score_episodes(sets[name])
        return cache_tr[name]

    log(f"scoring {split} sets")
    scored = {k: (sets[k], traces_of(k)) for k in ("nominal", "faulted")}
    result: dict[str, Any] = {"split": split, "config": cfg.__dict__, "staleness_guard": True,
                              "variants": {}}
    for name, (gc, declared) in VARIANTS.items():
        log(f"variant {name}")
        result["variants"][name] = run_variant(ckpt, calib, scored, gc, declared, cfg.target_per_hour)
    if cfg.protocol_b:
        gc, declared = VARIANTS[DEFAULT_VARIANT]
        ckpt_default, _ = calibrate_checkpoint(
            ckpt, calib, replace(gc, target_per_hour=cfg.target_per_hour), declared_envelope=declared
        )
        result["protocol_b"] = {}
        for domain in cfg.protocol_b_domains:
            log(f"protocol B: {domain}")
            result["protocol_b"][domain] = protocol_b(ckpt_default, sets, traces_of, domain=domain,
                                                      online=OnlineConfig())  # fmt: skip
            _write(out, split, result)
    result["seconds"] = time.time() - t0
    _write(out, split, result)
    return result


def _write(out: Path, split: str, result: dict[str, Any]) -> None:
    (out / f"results_{split}.json").write_text(json.dumps(result, indent=2, default=_jsonable))
    (out / f"results_{split}.md").write_text(render(result))


def _train(train: Episodes, cfg: StudyConfig, seed: int = 0):
    """The study's monitor: ``cfg.preset``, forward dynamics, one thread; ``seed`` draws the 15 %
    of validation episodes and seeds the training (the benchmark uses 0)."""
    from rapt.model import preset
    from rapt.train.config import TrainConfig
    from rapt.train.trainer import train_model

    perm = np.random.default_rng(seed).permutation(len(train))
    n_val = max(1, int(round(0.15 * len(train))))
    model = preset(cfg.preset, train.obs_dim, train.action_dim, objective="forward_dynamics")
    return train_model(train.select(perm[n_val:]), train.select(perm[:n_val]), model,
                       TrainConfig(max_updates=cfg.max_updates, threads=1, seed=seed), progress=False)  # fmt: skip


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def _f(x: Any, nd: int = 2) -> str:
    return "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.{nd}f}"


def _falls(n: dict[str, Any]) -> str:
    if "nominal_falls" not in n:  # results of earlier versions
        return "- | -"
    return (f"{n['nominal_falls']}: {n['alarms_before_fall']} | "
            f"{_f(n['standing_false_alarms_per_hour'])} ({_f(n['standing_false_alarms_per_hour_upper'])})")


def render(result: dict[str, Any]) -> str:
    """The study's tables in Markdown."""
    lines = [f"## False alarms per hour ({result['split']} sets, task {result['config']['task']})", "",
             "| gates | nominal h | false alarms | per h (95 % bound) | held-out bound at calibration "
             "| nominal falls: alarms ≤ 3 s before | without those: per h (95 % bound) "
             "| caught, all faulted | caught, survived | obs. scaling caught |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    if result.get("staleness_guard"):
        lines[1:1] = ["", "Every row is the monitor as it deploys by default: its gates and the "
                      "staleness guard (frozen channels)."]
    for name, v in result["variants"].items():
        n, f, c = v["nominal"], v["faulted"], v["calibration"]
        scaling = f["per_fault_caught"].get("obs_scaling", {}).get("caught")
        lines.append(
            f"| {name} | {n['nominal_hours']:.1f} | {n['false_alarm_events']} | "
            f"{_f(n['false_alarms_per_hour'])} ({_f(n['false_alarms_per_hour_upper'])}) | "
            f"{_f(c.get('per_hour_upper_bound'))} | {_falls(n)} | {_f(f['caught_after_onset'], 3)} | "
            f"{_f(f['caught_survived'], 3)} | {_f(scaling, 2)} |"
        )
    lines += ["", "Per fault category (default gates: caught after the onset):", "",
              "| fault | episodes | caught |", "|---|---:|---:|"]  # fmt: skip
    default = result["variants"][DEFAULT_VARIANT]
    for k, r in default["faulted"]["per_fault_caught"].items():
        lines.append(f"| {k} | {r['episodes']} | {r['caught']:.2f} |")
    gates = default["nominal"].get("false_alarms_by_gate")
    if gates:
        lines += ["", "False alarms of the default gates, by deciding gate: "
                  + ", ".join(f"{g} {n}" for g, n in sorted(gates.items()))]
    for domain, rows in result.get("protocol_b", {}).items():
        if "nominal" not in next(iter(rows.values()), {}):  # results of earlier versions
            continue
        lines += ["", f"### Protocol B: {domain}", "",
                  "| calibration | nominal h | false alarms | per h (95 % bound) "
                  "| nominal falls: alarms before | standing: per h (95 % bound) | caught, all faulted "
                  "| caught, survived |", "|---|---:|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
        for name, row in rows.items():
            n, f = row["nominal"], row["faulted"]
            lines.append(f"| {name} | {n['nominal_hours']:.1f} | {n['false_alarm_events']} | "
                         f"{_f(n['false_alarms_per_hour'])} ({_f(n['false_alarms_per_hour_upper'])}) | "
                         f"{_falls(n)} | {_f(f['caught_after_onset'], 3)} | "
                         f"{_f(f['caught_survived'], 3)} |")  # fmt: skip
        for name, row in rows.items():
            if "online" in row:
                o = row["online"]
                lines += ["", f"{name}: {o['accepted_nominal']} nominal and "
                          f"{o['accepted_faulted']} faulted runs taken into the adaptation "
                          f"({o['refused_runs']} refused: an alarm, or CUSUM risk >= {o['max_cusum']:g}), "
                          f"{o['refits']} refits, {_f(o['minutes'], 1)} min in the end."]  # fmt: skip
        slow = ("obs_scaling", "motor_dynamics")
        cells = {name: row["faulted"].get("per_fault_caught", {}) for name, row in rows.items()}
        if any(cells.values()):
            lines += ["", "Slow faults caught: " + "; ".join(
                f"{name}: " + ", ".join(f"{k} {c[k]['caught']:.2f}" for k in slow if k in c)
                for name, c in cells.items() if c)]  # fmt: skip
    return "\n".join(lines) + "\n"


__all__ = ["StudyConfig", "plans", "render", "run_study"]
