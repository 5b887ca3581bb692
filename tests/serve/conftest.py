"""DDS tests stay on loopback, on a domain of their own, in bounded time.

The G1 episodes and the tiny monitor are the robot_io fixtures (tests/robot_io/conftest.py),
reused here rather than trained a second way.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import pytest

pytest.importorskip("cyclonedds", reason="rapt serve needs the dds extra: pip install 'rapt-monitor[dds]'")

from rapt.serve.dds import interface_config  # noqa: E402

# every participant of this test process, and every child it starts, keeps to loopback
os.environ["CYCLONEDDS_URI"] = interface_config("lo")

_spec = importlib.util.spec_from_file_location(
    "_robot_io_fixtures", Path(__file__).parents[1] / "robot_io" / "conftest.py"
)
_fixtures = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_fixtures)
g1_nominal = _fixtures.g1_nominal
g1_ckpt_dir = _fixtures.g1_ckpt_dir

_next = [0]


@pytest.fixture
def domain() -> int:
    """A DDS domain no other test (or other test process on this machine) is using."""
    _next[0] += 1
    return 100 + (os.getpid() * 7 + _next[0]) % 120
