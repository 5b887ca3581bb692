"""Parallel collection of episodes (local processes or Ray) into the core episode format.

Episode ``i`` of a collection with base seed ``K`` is a pure function of ``(K, i)``, the fault
plan and the settings, so the result does not depend on the backend, the number of workers or
on scheduling.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from rapt.distributed import BACKENDS, run_tasks
from rapt.errors import ConfigError
from rapt.sim.assets import POLICIES, ROBOT_MODELS, TASKS, check_choice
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


def _init_worker(task: str, policy: str, robot_model: str = "holosoma") -> None:
    """Once per worker process (see :mod:`rapt.distributed`): the simulator its episodes reuse."""
    _WORKER["sim"] = Simulator(task, policy, robot_model=robot_model)


def _run(job: tuple) -> EpisodeRecord:
    index, seed, fault, seconds, cfg, stop_on_fall = job
    rec = _WORKER["sim"].run(seed, seconds, fault=fault, randomization=cfg,
                             stop_on_fall=stop_on_fall)  # fmt: skip
    rec.meta["episode"] = index
    return rec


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
    backend: str = "local",
    address: str | None = None,
    robot_model: str = "holosoma",
):
    """Run ``episodes`` episodes and return them as :class:`rapt.data.Episodes`.

    Args:
        faults: ``none``, ``all`` or comma-separated names; episode i gets the (i mod n)-th fault.
        workers: local: processes, 1 runs in this process; ray: the CPUs of the local Ray
            started when no ``address`` is given.
        backend: ``local`` or ``ray`` (see :func:`rapt.distributed.run_tasks`).
        address: the Ray cluster to connect to (``auto``, ``HOST:6379``, ``ray://HOST:10001``).
        robot_model: ``holosoma`` (default) or ``mjlab``: the G1 MJCF the policies drive
            (``mjlab`` is a model-to-model gap, see :func:`rapt.sim.scene.build_g1`).

    Raises:
        rapt.distributed.TaskError: an episode failed (naming it); nothing partial is returned.
    """
    check_choice("task", task, TASKS)
    check_choice("policy", policy, POLICIES)
    check_choice("robot model", robot_model, ROBOT_MODELS)
    if episodes < 1:
        raise ConfigError(f"episodes={episodes} must be at least 1")
    if seconds < 2 * CONTROL_DT:
        raise ConfigError(f"seconds={seconds} must be at least {2 * CONTROL_DT}")
    if workers < 1:
        raise ConfigError(f"workers={workers} must be at least 1")
    if backend not in BACKENDS:
        raise ConfigError(f"backend={backend!r}: choose one of {', '.join(BACKENDS)}")
    cfg = randomization  # None: the task's default (see randomize.nominal_for)
    plan = fault_plan(episodes, faults)
    jobs = [
        (i, episode_seed(seed, i), plan[i], seconds, cfg, stop_on_fall) for i in range(episodes)
    ]
    records = run_tasks(_run, jobs, backend=backend, workers=min(workers, episodes),
                        address=address, initializer=_init_worker, initargs=(task, policy, robot_model),
                        progress=progress, label=f"{task}/{policy}")  # fmt: skip
    return to_episodes(records, task)


def _fault_reached(r: EpisodeRecord) -> bool:
    """False when the episode ended (a fall) before its fault's onset: the fault never acted."""
    return r.fault != "none" and 0 <= r.onset < r.obs.shape[0]


def to_episodes(records: list[EpisodeRecord], task: str):
    """Pack episode records into the core :class:`rapt.data.Episodes`.

    An episode that ended before its fault's onset is nominal up to its end (a faulted episode
    equals the nominal one of the same seed until the onset), so it is labelled nominal with
    fault ``none``; ``meta["fault_not_reached"]`` keeps the planned fault.
    """
    from rapt.data import Episodes
    from rapt.sim.sensors import channel_schema

    for r in records:
        if r.fault != "none" and not _fault_reached(r):
            r.meta["fault_not_reached"] = r.fault
            r.fault, r.onset = "none", -1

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
        channels=channel_schema(task),
    )


def save_atomic(eps, out: str | os.PathLike) -> Path:
    """Write ``eps`` to ``out`` (format by suffix); every format writes atomically."""
    return eps.save(out)


def collect_to_file(out: str | os.PathLike, **kwargs) -> Path:
    """:func:`collect` and :func:`save_atomic` the result to ``out``.

    Nothing is written unless every episode succeeded (a failed one raises before the save,
    and the save itself is atomic).
    """
    return save_atomic(collect(**kwargs), out)
