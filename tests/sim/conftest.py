"""Shared fixtures: the simulators are built once per module (building is cheap, policies are not)."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def walker():
    from rapt.sim import Simulator

    return Simulator("velocity", "ppo")


@pytest.fixture(scope="session")
def dancer():
    from rapt.sim import Simulator

    return Simulator("dance", "ppo")
