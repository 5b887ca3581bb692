"""numba's cached code of the fused step is dropped when any of its source files changes."""

from __future__ import annotations

import pytest

pytest.importorskip("numba")


def test_an_edit_to_any_source_drops_the_cached_code(tmp_path, monkeypatch):
    """numba checks only the defining file; the digest over all sources catches the rest."""
    from rapt.monitor.fused import cache

    kernels, step = tmp_path / "kernels.py", tmp_path / "step.py"
    kernels.write_text("A = 1\n")
    step.write_text("B = 1\n")
    monkeypatch.setattr(cache, "_sources", lambda: [kernels, step])
    cache.drop_stale()
    entry = tmp_path / "__pycache__" / "step.fused_step-20.py311.nbi"
    entry.write_bytes(b"compiled")
    cache.drop_stale()
    assert entry.exists()  # nothing changed: the cache stays
    kernels.write_text("A = 2\n")  # a callee's file, not the cached function's
    cache.drop_stale()
    assert not entry.exists()
