"""Simulation substrate: a Unitree G1 in MuJoCo driven by pretrained ONNX policies, with the paper's
15 fault categories injected in closed loop and parallel dataset collection.

Needs the ``sim`` extra (mujoco, onnxruntime) and the holosoma assets
(``rapt sim install-assets``). Nothing in the core library imports this package.
"""

from rapt.sim.assets import AssetsMissingError, assets_available, install_assets
from rapt.sim.faults import FAULTS, make_fault, parse_faults
from rapt.sim.randomize import NO_RANDOMIZATION, Randomization
from rapt.sim.rollout import EpisodeRecord, HookResponse, Simulator, StepInfo

__all__ = [
    "FAULTS",
    "NO_RANDOMIZATION",
    "AssetsMissingError",
    "EpisodeRecord",
    "HookResponse",
    "Randomization",
    "Simulator",
    "StepInfo",
    "assets_available",
    "install_assets",
    "make_fault",
    "parse_faults",
]
