"""Robot logs in and monitor results out: MCAP / ROS 1 and 2 bags / CSV, Unitree G1, Foxglove, rerun.

Needs the ``robot`` extra (``mcap``, ``mcap-ros2-support``, ``rosbags``, ``pyyaml``); the live
view needs ``rerun``. Nothing in the core imports this package.
"""

from rapt.robot_io.calibrate_logs import (
    calibrate_from_logs,
    recalibration_config,
)
from rapt.robot_io.drift import drift_report, write_drift
from rapt.robot_io.mapping import Mapping, Source, load_mapping, mapping_from_dict
from rapt.robot_io.resample import Gap, Resampled, resample
from rapt.robot_io.score import ScoredLog, load_log, read_log, score_log
from rapt.robot_io.train_logs import episodes_from_logs
from rapt.robot_io.unitree import export_lowstate_mcap, g1_mapping
from rapt.robot_io.writer import read_verdicts, write_annotated

__all__ = [
    "Gap",
    "Mapping",
    "Resampled",
    "ScoredLog",
    "Source",
    "calibrate_from_logs",
    "drift_report",
    "episodes_from_logs",
    "export_lowstate_mcap",
    "g1_mapping",
    "load_log",
    "load_mapping",
    "mapping_from_dict",
    "read_log",
    "read_verdicts",
    "recalibration_config",
    "resample",
    "score_log",
    "write_annotated",
    "write_drift",
]
