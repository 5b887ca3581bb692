"""Process-parallel collection of episodes into the core episode format.

Episode ``i`` of a collection with base seed ``K`` is a pure function of ``(K, i)``, the fault
plan and the settings, so the result does not depend on the number of workers or on scheduling.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from rapt.errors import ConfigError
from rapt.sim.assets import POLICIES, TASKS, check_choice
from rapt.sim.faults import parse_faults
from rapt.sim.randomize import Randomization
from rapt.sim.rollout import EpisodeRecord, Simulator
from rapt.sim.scene import CONTROL_DT
from rapt.sim.sensors import action_names, monitor_names

_WORKER: dict = {}


def episode_seed(seed: int, index: int) -> int:
    """The seed of episode ``index`` of a collection with base ``seed``."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0])


def fault_plan(episodes: int, faults: str | list[str]) -> list[str]:
    """Fault name per episode: ``none`` everywhere, or the chosen faults in turn."""
    names = parse_faults(faults) if isinstance(faults, str) else list(faults)
    return ["none"] * episodes if not names else [names[i % len(names)] for i in range(episodes)]


def _init_worker(task: str, policy: str) -> None:
    _WORKER["sim"] = Simulator(task, policy)


def _run(job: tuple) -> tuple[int, EpisodeRecord]:
    index, seed, fault, seconds, cfg, stop_on_fall = job
    rec = _WORKER["sim"].run(seed, seconds, fault=fault, randomization=cfg,
                             stop_on_fall=stop_on_fall)  # fmt: skip
    rec.meta["episode"] = index
    return index, rec


def collect(
    task: str = "velocity",
    policy: str = "ppo",
    episodes: int = 10,
    seconds: float = 10.0,
    faults: str | list[str] = "none",
    workers: int = 1,
    seed: int = 0,
    randomization: Randomization | None = None,
    stop_on_fall: bool = True,
    progress: bool = True,
):
    """Run ``episodes`` episodes and return them as :class:`rapt.data.Episodes`.

    Args:
        faults: ``none``, ``all`` or comma-separated names; episode i gets the (i mod n)-th fault.
        workers: processes; 1 runs in this process.
    """
    check_choice("task", task, TASKS)
    check_choice("policy", policy, POLICIES)
    if episodes < 1:
        raise ConfigError(f"episodes={episodes} must be at least 1")
    if seconds < 2 * CONTROL_DT:
        raise ConfigError(f"seconds={seconds} must be at least {2 * CONTROL_DT}")
    if workers < 1:
        raise ConfigError(f"workers={workers} must be at least 1")
    cfg = randomization  # None: the task's default (see randomize.nominal_for)
    plan = fault_plan(episodes, faults)
    jobs = [
        (i, episode_seed(seed, i), plan[i], seconds, cfg, stop_on_fall) for i in range(episodes)
    ]
    records: list[EpisodeRecord | None] = [None] * episodes
    with _progress(progress, episodes, f"{task}/{policy}") as advance:
        if workers == 1:
            _init_worker(task, policy)
            for job in jobs:
                i, rec = _run(job)
                records[i] = rec
                advance()
        else:
            ctx = mp.get_context("spawn")  # no inherited ONNX/MuJoCo state, same on every OS
            with ProcessPoolExecutor(min(workers, episodes), mp_context=ctx,
                                     initializer=_init_worker, initargs=(task, policy)) as pool:  # fmt: skip
                for fut in as_completed([pool.submit(_run, job) for job in jobs]):
                    i, rec = fut.result()
                    records[i] = rec
                    advance()
    return to_episodes(records, task)


def to_episodes(records: list[EpisodeRecord], task: str):
    """Pack episode records into the core :class:`rapt.data.Episodes`."""
    from rapt.data import Episodes

    return Episodes(
        obs=[r.obs for r in records],
        actions=[r.actions for r in records],
        dim_names=monitor_names(task),
        action_names=action_names(),
        dt=CONTROL_DT,
        labels=np.array([int(r.fault != "none") for r in records]),
        onsets=np.array([r.onset for r in records]),
        faults=[r.fault for r in records],
        step_labels=[r.step_labels for r in records],
        extras={
            "policy_obs": [r.policy_obs for r in records],
            "obs_clean": [r.obs_clean for r in records],
            "base_state": [r.base_state for r in records],
        },
        meta=[r.meta for r in records],
        source=f"rapt sim collect ({task})",
    )


def save_atomic(eps, out: str | os.PathLike) -> Path:
    """Write ``eps`` to ``out`` (format by suffix); every format writes atomically."""
    return eps.save(out)


def collect_to_file(out: str | os.PathLike, **kwargs) -> Path:
    """:func:`collect` and :func:`save_atomic` the result to ``out``."""
    return save_atomic(collect(**kwargs), out)


class _progress:
    """A rich progress bar (or nothing) yielding an ``advance()`` callable."""

    def __init__(self, enabled: bool, total: int, label: str):
        self.enabled, self.total, self.label = enabled, total, label

    def __enter__(self):
        if not self.enabled:
            return lambda: None
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

        self._bar = Progress("[bold]{task.description}", BarColumn(), MofNCompleteColumn(),
                             TimeRemainingColumn(), transient=False)  # fmt: skip
        self._bar.__enter__()
        tid = self._bar.add_task(self.label, total=self.total)
        return lambda: self._bar.advance(tid)

    def __exit__(self, *exc):
        if self.enabled:
            self._bar.__exit__(*exc)
        return False
