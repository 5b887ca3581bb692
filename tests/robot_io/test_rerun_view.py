"""The optional rerun view records risk, gates and top dimensions (to an .rrd file here)."""

from __future__ import annotations

import numpy as np
import pytest

from rapt.monitor.verdict import Verdict


def test_rerun_view_writes_a_recording(tmp_path):
    """Logging a calm and an alarming verdict writes a non-trivial .rrd recording."""
    pytest.importorskip("rerun")
    from rapt.robot_io.rerun_view import RerunView

    names = ["a", "b", "c"]
    view = RerunView(names, save=tmp_path / "run.rrd", top=2)
    calm = Verdict(
        0, False, 0.2, {"local": 0.2, "global": 0.1, "range": 0.0}, (), np.zeros(3, np.float32)
    )
    alarm = Verdict(
        1,
        True,
        3.0,
        {"local": 3.0, "global": 0.5, "range": 0.1},
        ("b",),
        np.array([0.1, 9.0, 2.0], np.float32),
    )
    view.log(calm, 10**9)
    view.log(alarm, 10**9 + 20_000_000)
    view.close()
    data = (tmp_path / "run.rrd").read_bytes()
    assert len(data) > 500
    assert b"rapt/top/b" in data and b"rapt/top/a" not in data  # only the top-2 at the alarm
