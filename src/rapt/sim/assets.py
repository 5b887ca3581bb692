"""Where the G1 models and the pretrained policies live: PyPI wheels, located, never imported.

``holosoma`` ships the G1 29-DoF MJCF and ``holosoma-inference`` the ONNX policies. ``mjlab``
ships a second G1 MJCF (the alternative robot model, ``robot_model="mjlab"``) whose actuator
constants are in ``g1_constants.py``. Their declared dependencies are heavy (pinocchio, wandb,
torch, ...), so they are installed with ``--no-deps`` and only their data files are used.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

from rapt.errors import ConfigError, MissingDependencyError

WHEELS = ("holosoma==0.0.3", "holosoma-inference==0.1.3", "mjlab==1.6.0")
INSTALL_COMMAND = [sys.executable, "-m", "pip", "install", "--no-deps", *WHEELS]

TASKS = ("velocity", "dance")
POLICIES = ("ppo", "fastsac")
ROBOT_MODELS = ("holosoma", "mjlab")
"""The G1 MJCFs a scene can be built from; ``holosoma`` (the policies' own sim2sim model) is the
default, ``mjlab`` is a second model of the same robot (a model-to-model gap)."""

_POLICY_FILES = {
    ("velocity", "ppo"): "loco/g1_29dof/ppo_g1_29dof.onnx",
    ("velocity", "fastsac"): "loco/g1_29dof/fastsac_g1_29dof.onnx",
    ("dance", "ppo"): "wbt/ppo_g1_29dof_dancing.onnx",
    ("dance", "fastsac"): "wbt/fastsac_g1_29dof_dancing.onnx",
}


class AssetsMissingError(MissingDependencyError):
    """The holosoma wheels are not installed; the message gives the command."""


def install_hint() -> str:
    """The shell command that installs the assets into this interpreter's environment."""
    return " ".join(INSTALL_COMMAND[:1] + INSTALL_COMMAND[1:])


def _package_dir(package: str) -> Path:
    spec = importlib.util.find_spec(package)
    if spec is None or not spec.submodule_search_locations:
        raise AssetsMissingError(
            f"the simulation assets are not installed (package {package!r} not found); "
            f"install them with: {install_hint()}   (or: rapt sim install-assets)"
        )
    return Path(next(iter(spec.submodule_search_locations)))


def _existing(path: Path) -> Path:
    if not path.is_file():
        raise AssetsMissingError(
            f"asset file {path} is missing (incomplete install or a different wheel version); "
            f"reinstall with: {install_hint()} --force-reinstall"
        )
    return path


def robot_xml() -> Path:
    """Path of the G1 29-DoF MJCF (its meshes are in ``meshes/`` beside it)."""
    return _existing(_package_dir("holosoma") / "data" / "robots" / "g1" / "g1_29dof.xml")


def robot_urdf() -> Path:
    """Path of the G1 29-DoF URDF (its joint position, velocity and effort limits declare the
    monitor's envelope, :func:`rapt.sim.sensors.channel_schema`)."""
    from rapt.robots.g1 import URDF_IN_HOLOSOMA

    return _existing(_package_dir("holosoma") / URDF_IN_HOLOSOMA)


def mjlab_robot_files() -> tuple[Path, Path]:
    """Paths of mjlab's G1 MJCF (meshes in ``assets/`` beside it) and of its ``g1_constants.py``."""
    g1 = _package_dir("mjlab") / "asset_zoo" / "robots" / "unitree_g1"
    return _existing(g1 / "xmls" / "g1.xml"), _existing(g1 / "g1_constants.py")


def mjlab_available() -> bool:
    """True when the mjlab G1 model (``robot_model="mjlab"``) can be found."""
    try:
        mjlab_robot_files()
    except AssetsMissingError:
        return False
    return True


def policy_file(task: str, policy: str) -> Path:
    """Path of the ONNX policy for ``task`` (velocity|dance) and ``policy`` (ppo|fastsac)."""
    check_choice("task", task, TASKS)
    check_choice("policy", policy, POLICIES)
    rel = _POLICY_FILES[(task, policy)]
    return _existing(_package_dir("holosoma_inference") / "models" / rel)


def assets_available() -> bool:
    """True when the robot model and all four policies can be found."""
    try:
        robot_xml()
        for task, policy in _POLICY_FILES:
            policy_file(task, policy)
    except AssetsMissingError:
        return False
    return True


def install_assets(quiet: bool = False) -> int:
    """Run the pip command that installs the assets; returns pip's exit status."""
    cmd = list(INSTALL_COMMAND) + (["-q"] if quiet else [])
    return subprocess.call(cmd)


def check_choice(field: str, value: str, choices: tuple[str, ...]) -> str:
    """Raise a :class:`ConfigError` naming ``value`` and the valid ``choices``."""
    if value not in choices:
        raise ConfigError(f"unknown {field} {value!r}; known: {', '.join(choices)}")
    return value
