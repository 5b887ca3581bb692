"""The deploy runtime: numpy only (no torch import)."""

from rapt.monitor.monitor import BatchMonitor, BatchVerdict, Monitor
from rapt.monitor.scorer import Scorer
from rapt.monitor.verdict import Verdict

__all__ = ["BatchMonitor", "BatchVerdict", "Monitor", "Scorer", "Verdict"]
