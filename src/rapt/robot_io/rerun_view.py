"""Optional live view in rerun: risk, each gate and the top-scoring dimensions as time series.

Entity paths: ``rapt/risk``, ``rapt/gates/{local,global,range}``, ``rapt/threshold`` (1.0),
``rapt/top/<dim>`` (the ``top`` highest per-dimension NLL scores at each alarm) and a text log
``rapt/alarms``. Needs ``rerun-sdk`` (``pip install 'rapt-monitor[rerun]'``).
"""

from __future__ import annotations

import os

import numpy as np

from rapt._deps import require
from rapt.monitor.verdict import Verdict


class RerunView:
    """Stream verdicts to a rerun viewer (``spawn``), a running one, or an ``.rrd`` file (``save``)."""

    def __init__(
        self,
        dim_names: list[str],
        spawn: bool = True,
        save: str | os.PathLike | None = None,
        top: int = 5,
        app_id: str = "rapt-monitor",
    ) -> None:
        self.rr = require("rerun", extra="rerun", purpose="the live rerun view (--rerun)")
        self.dim_names, self.top = dim_names, top
        self.rr.init(app_id, spawn=spawn and save is None)
        if save is not None:
            self.rr.save(str(save))

    def log(self, v: Verdict, time_ns: int) -> None:
        """Log one verdict at log time ``time_ns``."""
        rr = self.rr
        rr.set_time("log_time", timestamp=time_ns / 1e9)
        rr.log("rapt/risk", rr.Scalars(min(v.risk, 1e6)))
        rr.log("rapt/threshold", rr.Scalars(1.0))
        for g, x in v.gates.items():
            rr.log(f"rapt/gates/{g}", rr.Scalars(float(x)))
        if v.is_anomaly:
            scores = np.nan_to_num(np.asarray(v.scores, np.float64), nan=0.0, posinf=1e6)
            for i in np.argsort(scores)[::-1][: self.top]:
                rr.log(f"rapt/top/{self.dim_names[i]}", rr.Scalars(float(scores[i])))
            rr.log(
                "rapt/alarms",
                rr.TextLog(
                    f"step {v.t}: risk {v.risk:.2f} ({v.gate}) {', '.join(v.triggered[:5])}",
                    level="ERROR",
                ),
            )

    def close(self) -> None:
        self.rr.disconnect()
