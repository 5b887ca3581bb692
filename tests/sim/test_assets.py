"""Asset lookup: files found by importlib, a missing package names the install command."""

from __future__ import annotations

import importlib.util

import pytest

from rapt.errors import ConfigError
from rapt.sim import assets

pytest.importorskip("mujoco", reason="needs the sim extra: pip install 'rapt-monitor[sim]'")
pytest.importorskip("onnxruntime", reason="needs the sim extra: pip install 'rapt-monitor[sim]'")

from rapt.sim.assets import assets_available, install_hint  # noqa: E402

needs_assets = pytest.mark.skipif(
    not assets_available(), reason=f"holosoma assets missing; install with: {install_hint()}"
)


def test_missing_assets_error_gives_exact_install_command(monkeypatch):
    """With holosoma absent the error quotes the pip command and the CLI alternative."""
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda n, *a: None if n.startswith("holosoma") else real(n, *a)
    )
    with pytest.raises(assets.AssetsMissingError) as err:
        assets.robot_xml()
    msg = str(err.value)
    assert "pip install --no-deps holosoma==0.0.3 holosoma-inference==0.1.3" in msg
    assert "rapt sim install-assets" in msg
    assert not assets.assets_available()


def test_unknown_task_and_policy_are_named_with_choices():
    """A typo names the bad value and lists the valid ones."""
    with pytest.raises(ConfigError, match=r"unknown task 'walk'; known: velocity, dance"):
        assets.policy_file("walk", "ppo")
    with pytest.raises(ConfigError, match=r"unknown policy 'sac'; known: ppo, fastsac"):
        assets.policy_file("velocity", "sac")


@needs_assets
def test_all_four_policies_and_the_robot_are_found():
    """The installed wheels provide the MJCF and the four ONNX policies."""
    assert assets.robot_xml().name == "g1_29dof.xml"
    for task in assets.TASKS:
        for pol in assets.POLICIES:
            assert assets.policy_file(task, pol).suffix == ".onnx"
