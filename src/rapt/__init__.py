"""rapt-monitor: calibrated out-of-distribution monitoring for learned robot policies.

The names here are the promised API; everything else is importable but may change. Importing
``rapt`` never imports torch (training lives in ``rapt.train``, which needs the ``train`` extra).
"""

from rapt.calibrate import Calibration, GateConfig
from rapt.checkpoint import Checkpoint
from rapt.data import Episodes, split_episodes
from rapt.errors import CheckpointError, DataError, RaptError
from rapt.model import ModelConfig, preset
from rapt.monitor import BatchMonitor, Monitor, Verdict

__version__ = "0.1.0"

__all__ = [
    "BatchMonitor",
    "Calibration",
    "Checkpoint",
    "CheckpointError",
    "DataError",
    "Episodes",
    "GateConfig",
    "ModelConfig",
    "Monitor",
    "RaptError",
    "Verdict",
    "preset",
    "split_episodes",
]
