"""Task backends: order, per-worker initialisation, failures, Ray retries and local-vs-Ray equality."""

from __future__ import annotations

import importlib
import sys
import textwrap

import numpy as np
import pytest

from rapt.distributed import RayMissingError, TaskError, run_tasks
from rapt.errors import ConfigError, MissingDependencyError

# Spawned pool workers unpickle functions by module name: the helpers live in a real module on
# sys.path (spawn children inherit the parent's sys.path), not in this test module.
HELPERS = """
import math
import os
import time

STATE = {"inits": 0}


def init(tag):
    STATE["inits"] += 1
    STATE["tag"] = tag


def slow_square(x):
    time.sleep(0.02 * (5 - x % 5))  # later items finish first
    return x * x, os.getpid(), STATE["inits"], STATE.get("tag")


def root(x):
    return math.sqrt(x)  # ValueError for x < 0
"""


@pytest.fixture(scope="module")
def helpers(tmp_path_factory):
    root = tmp_path_factory.mktemp("helpers")
    (root / "_rapt_dist_helpers.py").write_text(textwrap.dedent(HELPERS))
    sys.path.insert(0, str(root))
    try:
        yield importlib.import_module("_rapt_dist_helpers")
    finally:
        sys.path.remove(str(root))
        sys.modules.pop("_rapt_dist_helpers", None)


@pytest.mark.parametrize("workers", [1, 2])
def test_local_results_in_item_order_and_one_init_per_worker(helpers, workers):
    out = run_tasks(helpers.slow_square, range(10), workers=workers, initializer=helpers.init,
                    initargs=("t",), progress=False)  # fmt: skip
    assert [r[0] for r in out] == [x * x for x in range(10)]
    pids = {r[1] for r in out}
    assert len(pids) <= workers and all(r[2:] == (1, "t") for r in out)  # built once per process


def test_local_failing_task_names_its_index_and_chains_the_cause(helpers):
    for workers in (1, 2):
        with pytest.raises(TaskError, match=r"roots: task 2 \(item -1\) failed: ValueError") as err:
            run_tasks(helpers.root, [1, 4, -1, 9], workers=workers, progress=False, label="roots")
        assert err.value.index == 2 and err.value.item == -1
        assert isinstance(err.value.__cause__, ValueError)


def test_progress_callback_and_argument_checks(helpers):
    seen = []
    assert run_tasks(helpers.root, [4, 9], progress=lambda d, n: seen.append((d, n))) == [2, 3]
    assert seen == [(1, 2), (2, 2)]
    assert run_tasks(helpers.root, [], progress=False) == []
    with pytest.raises(ConfigError, match="backend='spark'"):
        run_tasks(helpers.root, [1], backend="spark")
    with pytest.raises(ConfigError, match="workers=0"):
        run_tasks(helpers.root, [1], workers=0)


def test_ray_missing_is_a_config_error_with_the_install_command(helpers, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    with pytest.raises(ConfigError, match=r"pip install 'rapt-monitor\[ray\]'") as err:
        run_tasks(helpers.root, [1], backend="ray", progress=False)
    assert isinstance(err.value, RayMissingError | MissingDependencyError)


def test_collect_to_file_writes_nothing_when_an_episode_fails(tmp_path, monkeypatch):
    """A fake episode function (no simulator): episode 1 fails, so no file and no temporary."""
    pytest.importorskip("mujoco", reason="rapt.sim.collect needs the sim extra")
    from rapt.sim import collect as collect_mod

    def fake_run(job):
        if job[0] == 1:
            raise RuntimeError("simulated crash")
        return object()  # episode 0 succeeds, but is never written on its own

    monkeypatch.setattr(collect_mod, "_init_worker", lambda task, policy, robot_model="holosoma": None)
    monkeypatch.setattr(collect_mod, "_run", fake_run)
    out = tmp_path / "eps.npz"
    with pytest.raises(TaskError, match="velocity/ppo: task 1 .*simulated crash"):
        collect_mod.collect_to_file(out, episodes=3, seconds=0.5, workers=1, progress=False)
    assert not out.exists() and not list(tmp_path.iterdir())


# ------------------------------------------------------------------------------------------ Ray


@pytest.fixture(scope="module")
def ray_local():
    ray = pytest.importorskip("ray", reason="needs Ray: pip install 'rapt-monitor[ray]'")
    import logging

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             logging_level=logging.WARNING)  # fmt: skip
    yield ray
    ray.shutdown()


def test_ray_retries_a_task_whose_worker_died(ray_local, tmp_path):
    def die_once(path):  # nested: Ray ships it by value
        import os
        from pathlib import Path

        if not Path(path).exists():
            Path(path).touch()
            os._exit(1)
        return Path(path).name

    paths = [str(tmp_path / f"marker{i}") for i in range(2)]
    assert run_tasks(die_once, paths, backend="ray", retries=1, progress=False) == [
        "marker0",
        "marker1",
    ]


def test_ray_task_that_always_dies_or_raises_is_named(ray_local, tmp_path):
    def die_on_two(x):
        import os

        if x == 2:
            os._exit(1)
        return x

    with pytest.raises(TaskError, match=r"dying: task 2 \(item 2\) failed: .*after 1 retries"):
        run_tasks(die_on_two, [0, 1, 2], backend="ray", retries=1, progress=False, label="dying")

    def raise_on_one(x):  # an exception is not retried: the attempt counter stays at 1
        from pathlib import Path

        with open(Path(tmp_path) / f"attempts{x}", "a") as f:
            f.write("x")
        if x == 1:
            raise ValueError("bad item")
        return x

    with pytest.raises(TaskError, match=r"task 1 \(item 1\) failed: ValueError: bad item") as err:
        run_tasks(raise_on_one, [0, 1], backend="ray", retries=2, progress=False)
    assert isinstance(err.value.__cause__, ValueError)
    assert (tmp_path / "attempts1").read_text() == "x"


@pytest.mark.slow
def test_ray_collect_equals_local_collect(ray_local):
    pytest.importorskip("mujoco", reason="needs the sim extra: pip install 'rapt-monitor[sim]'")
    from rapt.sim.assets import assets_available, install_hint
    from rapt.sim.collect import collect

    if not assets_available():
        pytest.skip(f"holosoma assets missing; install with: {install_hint()}")
    kw = dict(task="velocity", episodes=2, seconds=0.5, faults="all", seed=3, progress=False)
    on_ray = collect(workers=2, backend="ray", **kw)
    local = collect(workers=1, backend="local", **kw)
    assert on_ray.faults == local.faults == ["push", "payload"]
    assert np.array_equal(on_ray.labels, local.labels)
    assert np.array_equal(on_ray.onsets, local.onsets)
    assert on_ray.meta == local.meta
    for key in ("obs", "actions", "step_labels"):
        for a, b in zip(getattr(on_ray, key), getattr(local, key), strict=True):
            assert np.array_equal(a, b), key
    for key, arrays in local.extras.items():
        for a, b in zip(on_ray.extras[key], arrays, strict=True):
            assert np.array_equal(a, b), key
    assert on_ray.obs[0].flags.writeable  # results are copies, not read-only object-store views
