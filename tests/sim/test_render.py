"""Offscreen rendering: PNG keyframes of a short episode (needs an OSMesa or EGL backend)."""

from __future__ import annotations

import pytest

pytest.importorskip("mujoco", reason="needs the sim extra: pip install 'rapt-monitor[sim]'")
pytest.importorskip("onnxruntime", reason="needs the sim extra: pip install 'rapt-monitor[sim]'")

from rapt.sim.assets import assets_available, install_hint  # noqa: E402

needs_assets = pytest.mark.skipif(
    not assets_available(), reason=f"holosoma assets missing; install with: {install_hint()}"
)

pytestmark = [needs_assets, pytest.mark.slow]


def test_png_writer_produces_a_valid_png(tmp_path):
    """The dependency-free PNG encoder writes a decodable file signature and size."""
    import numpy as np

    from rapt.sim.render import write_png

    img = np.zeros((4, 5, 3), np.uint8)
    img[1, 2] = (255, 0, 0)
    write_png(tmp_path / "a.png", img)
    raw = (tmp_path / "a.png").read_bytes()
    assert raw[:8] == b"\x89PNG\r\n\x1a\n" and int.from_bytes(raw[16:20], "big") == 5


def test_play_writes_keyframes_including_onset(tmp_path):
    """`play` into a directory writes evenly spaced keyframes plus the onset frame."""
    import subprocess
    import sys

    code = (
        "from rapt.sim.render import play_episode;"
        f"r, f = play_episode({str(tmp_path / 'kf')!r}, seconds=1.0, fault='push', onset_s=0.5,"
        " keyframes=2, width=160, height=120); print(len(f))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    if proc.returncode != 0 and "offscreen rendering failed" in proc.stderr:
        pytest.skip("no offscreen GL backend: apt-get install libosmesa6")
    assert proc.returncode == 0, proc.stderr
    files = sorted((tmp_path / "kf").glob("*.png"))
    assert [f.name for f in files] == [
        "frame_000.00s.png",
        "frame_000.50s.png",
        "frame_000.98s.png",
    ]
    assert all(f.stat().st_size > 1000 for f in files)
