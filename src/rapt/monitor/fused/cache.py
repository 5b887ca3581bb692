"""Compiled code that matches the sources: numba's on-disk cache, keyed by all of them.

numba caches each compiled function next to the file that defines it and checks only that file's
time stamp, not those of the functions it calls or inlines. The fused step spans several files
(and :mod:`rapt.model.gaussian`), so an edit to ``kernels.py`` alone would leave ``step.py``'s
cached :func:`~rapt.monitor.fused.fused_step` running the old code. :func:`drop_stale` runs before
the first function is compiled: when the sources' digest differs from the one recorded beside the
cache, the cached code is removed and numba compiles afresh (a few seconds, once).

Only the in-tree cache (``__pycache__`` beside the sources, the one numba uses when it can write
there) can go stale this way: an installed package's files all get new time stamps when it is
reinstalled, which invalidates every entry.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from rapt.model import gaussian

_HERE = Path(__file__).resolve().parent
_STAMP = "rapt-fused-sources.sha256"


def _sources() -> list[Path]:
    return [*sorted(_HERE.glob("*.py")), Path(gaussian.__file__).resolve()]


def digest() -> str:
    """SHA-256 over the fused step's sources."""
    h = hashlib.sha256()
    for path in _sources():
        h.update(path.name.encode() + b"\0" + path.read_bytes())
    return h.hexdigest()


def drop_stale() -> None:
    """Remove numba's cached code of the fused step when any of its sources changed."""
    try:
        now = digest()
        caches = sorted({p.parent / "__pycache__" for p in _sources()})
        for cache in caches:
            stamp = cache / _STAMP
            if stamp.exists() and stamp.read_text() == now:
                continue
            cache.mkdir(exist_ok=True)
            for f in [*cache.glob("*.nbi"), *cache.glob("*.nbc")]:
                f.unlink(missing_ok=True)
            tmp = cache / f".{_STAMP}.{os.getpid()}"
            tmp.write_text(now)
            os.replace(tmp, stamp)
    except OSError:  # a read-only tree: numba caches elsewhere, keyed by fresh time stamps
        pass
