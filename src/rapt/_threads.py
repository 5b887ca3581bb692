"""How many threads torch and the BLAS may use: one choice for training, calibration and scoring.

Torch starts one intra-op thread per logical CPU. On a machine whose cores are busy with other
work, that oversubscribes: on the project's 2-core CI machine with two other jobs running, 50
updates of the ``cpu`` preset took 27.5 s of CPU (34.7 s wall) with 2 threads against 5.3 s (7.7 s
wall) with one (docs/reliability.md, "Threads"). The networks here are small and their GRU is
sequential, so a second thread rarely pays even on an idle machine.

The rule (:func:`choose_threads`), first match wins:

1. an explicit count (``--threads N``, ``TrainConfig(threads=N)``);
2. ``RAPT_THREADS``, then ``OMP_NUM_THREADS``, from the environment;
3. one thread for a model below :data:`SMALL_MODEL_PARAMS` parameters (every preset but
   ``paper``), where one thread was measured faster;
4. otherwise the physical cores this process may run on, less the machine's load (1-minute load
   average), at least one.
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass

from rapt.errors import ConfigError

ENV_VARS = ("RAPT_THREADS", "OMP_NUM_THREADS")
"""Environment variables that set the count, in order of precedence."""

SMALL_MODEL_PARAMS = 1_000_000
"""Below this many parameters one thread is used unless a count is given (measured faster)."""


@dataclass(frozen=True)
class ThreadChoice:
    n: int
    """The number of threads."""
    reason: str
    """Why, in words (printed by ``rapt train`` and stored in the training record)."""


def usable_cpus() -> list[int]:
    """The logical CPUs this process may run on (its affinity where the OS has one)."""
    try:
        return sorted(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - macOS, Windows
        return list(range(os.cpu_count() or 1))


def physical_cores(cpus: list[int]) -> int:
    """Distinct physical cores among ``cpus`` (hyper-threads of one core count once)."""
    cores = set()
    for c in cpus:
        base = f"/sys/devices/system/cpu/cpu{c}/topology"
        try:
            with open(f"{base}/physical_package_id") as f:
                pkg = f.read().strip()
            with open(f"{base}/core_id") as f:
                core = f.read().strip()
        except OSError:
            return len(cpus)  # no topology: count logical CPUs
        cores.add((pkg, core))
    return max(1, len(cores))


def _load() -> float:
    try:
        return os.getloadavg()[0]
    except (AttributeError, OSError):  # pragma: no cover
        return 0.0


def _from_env(env: Mapping[str, str]) -> ThreadChoice | None:
    for var in ENV_VARS:
        raw = env.get(var, "").strip()
        if not raw:
            continue
        try:
            n = int(raw)
        except ValueError:
            n = 0
        if n < 1:
            raise ConfigError(f"{var}={raw!r}; set a whole number of threads >= 1 (e.g. {var}=1) "
                              "or unset it to let rapt choose")  # fmt: skip
        return ThreadChoice(n, f"{var}={n}")
    return None


def choose_threads(
    requested: int | None = None,
    parameters: int | None = None,
    *,
    env: Mapping[str, str] | None = None,
    cpus: int | None = None,
    load: float | None = None,
) -> ThreadChoice:
    """The thread count for work on a model of ``parameters`` parameters (None: unknown size).

    ``requested`` > 0 is taken as given; 0 or None chooses by the rule in the module docstring.
    ``env``, ``cpus`` (physical cores available) and ``load`` default to this process's
    environment, affinity and the 1-minute load average (tests pass them).
    """
    if requested is not None and requested < 0:
        raise ConfigError(f"threads={requested}; use 0 (let rapt choose) or a count >= 1")
    if requested:
        return ThreadChoice(int(requested), f"threads={requested} given")
    chosen = _from_env(os.environ if env is None else env)
    if chosen is not None:
        return chosen
    if parameters is not None and parameters < SMALL_MODEL_PARAMS:
        return ThreadChoice(1, f"1 thread: {parameters:,} parameters is a small model, where one "
                               "thread is faster than several")  # fmt: skip
    n_cpu = physical_cores(usable_cpus()) if cpus is None else cpus
    busy = _load() if load is None else load
    free = max(1, min(n_cpu, int(math.floor(n_cpu - busy + 1e-9))))
    return ThreadChoice(free, f"{free} thread(s): {n_cpu} physical core(s), load {busy:.1f}")


def apply_threads(n: int) -> None:
    """Use ``n`` threads in torch (when it is imported) and in the BLAS numpy calls."""
    import sys

    torch = sys.modules.get("torch")
    if torch is not None and torch.get_num_threads() != n:
        torch.set_num_threads(n)
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # threadpoolctl comes with scikit-learn (the train extra)
        return
    threadpool_limits(limits=n, user_api="blas")


@contextlib.contextmanager
def blas_threads(n: int):
    """Within the block, numpy's BLAS uses at most ``n`` threads (no-op without threadpoolctl)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # threadpoolctl comes with scikit-learn (the train extra)
        yield
        return
    with threadpool_limits(limits=n, user_api="blas"):
        yield
