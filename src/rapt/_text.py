"""Small text helpers shared by reports: durations a reader can take in at a glance."""

from __future__ import annotations

import math


def duration(seconds: float) -> str:
    """``0.02 s``, ``2 s``, ``2.5 s``, ``45 s``, ``1.8 min``, ``3.2 h``: never "0.0 minutes"."""
    s = float(seconds)
    if not math.isfinite(s):
        return f"{s} s"
    a = abs(s)
    if a < 10:
        return f"{s:.2g} s"
    if a < 90:
        return f"{s:.0f} s"
    if a < 90 * 60:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.1f} h"


__all__ = ["duration"]
