"""The keyframe of a simulated episode: qpos rebuilt from base_state + obs_clean, one PNG."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "osmesa")  # chosen when mujoco is first imported

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from rapt.data.synthetic import generate_oscillators  # noqa: E402
from rapt.explain import build_evidence  # noqa: E402
from rapt.explain.keyframe import (  # noqa: E402
    RenderingUnavailable,
    recorded_qpos,
    render_keyframe,
    use_renderer,
)


def _sim_ready() -> bool:
    try:
        import mujoco  # noqa: F401
        import onnxruntime  # noqa: F401

        from rapt.sim.assets import assets_available
    except ImportError:
        return False
    return assets_available()


needs_sim = pytest.mark.skipif(not _sim_ready(), reason="needs the sim extra and the G1 assets")


@pytest.fixture(scope="module")
def pushed():
    """One 4 s walk with a push, recorded like `rapt sim collect`."""
    from rapt.sim.collect import collect

    return collect(task="velocity", policy="ppo", episodes=1, seconds=4, faults="push", seed=0,
                   progress=False)


@needs_sim
@pytest.mark.slow
def test_rebuilt_qpos_puts_the_feet_on_the_floor(pushed):
    """Rebuilt poses stand on the floor; dropping the default-pose offset lifts them off it."""
    import mujoco

    from rapt.sim.scene import DEFAULT_POSE, JOINTS, build_g1, lowest_point

    g1, ep = build_g1(), pushed[0]
    data = mujoco.MjData(g1.model)
    end = ep.meta["fall_step"] if ep.meta.get("fell") else ep.length
    for offset, expect_on_floor in ((DEFAULT_POSE, True), (np.zeros_like(DEFAULT_POSE), False)):
        lows = []
        for t in np.linspace(10, end - 1, 5).astype(int):
            data.qpos[:] = recorded_qpos(ep.extras["base_state"][t], ep.extras["obs_clean"][t],
                                         pushed.dim_names, list(JOINTS), offset, g1.qpos_adr,
                                         g1.model.nq)
            mujoco.mj_forward(g1.model, data)
            lows.append(lowest_point(g1, data))
        on_floor = bool(np.all(np.abs(lows) < 0.03))
        assert on_floor == expect_on_floor, (offset[:3], lows)


@needs_sim
@pytest.mark.slow
def test_keyframe_png_of_the_robot(pushed, tmp_path):
    """A PNG of the robot is written (skipped where no GL backend exists)."""
    from rapt.sim.render import G1Keyframe

    ep = pushed[0]
    path, note = render_keyframe(ep, pushed.dim_names, ep.length // 2, tmp_path / "keyframe.png",
                                 width=160, height=120, renderer=G1Keyframe())  # fmt: skip
    if path is None and "rendering unavailable" in note:
        pytest.skip(note)
    assert path is not None, note
    raw = path.read_bytes()
    assert raw[:8] == b"\x89PNG\r\n\x1a\n" and int.from_bytes(raw[16:20], "big") == 160
    assert len(raw) > 5000  # a textured floor and a robot, not a blank frame


def test_non_simulator_episode_gets_a_note_not_a_keyframe(dynamics_ckpt, tmp_path):
    """Episodes without base_state still give a package; the keyframe degrades to a note."""
    eps = generate_oscillators(1, 10.0, "bias", seed=7)
    ev = build_evidence(dynamics_ckpt, eps, 0, tmp_path)
    assert not (tmp_path / "keyframe.png").exists() and "keyframe" not in ev["figures"]
    assert ev["figures"]["keyframe_note"].startswith("no keyframe: not a simulator episode")


def test_recorded_qpos_names_a_missing_joint():
    """obs_clean without the q_<joint> columns is refused with the missing name."""
    with pytest.raises(KeyError, match="q_b"):
        recorded_qpos(np.r_[0, 0, 0.8, 1, 0, 0, 0, np.zeros(6)], np.zeros(1), ["q_a"],
                      ["a", "b"], np.zeros(2), np.array([7, 8]), 9)


class _FakeEpisode:
    extras = {"base_state": np.zeros((3, 13)), "obs_clean": np.zeros((3, 2))}


def test_the_installed_renderer_draws_and_its_failures_become_notes(tmp_path):
    """render_keyframe hands the episode to the installed renderer; without one, or when it
    cannot draw, the keyframe is a note that says why."""
    calls = []

    def drawing(ep, dim_names, step, path, width, height):
        calls.append((dim_names, step, width, height))
        path.write_bytes(b"png")

    def no_gl(*_args):
        raise RenderingUnavailable("no GL backend\nsecond line")

    def missing(*_args):
        raise ImportError("No module named 'mujoco'")

    ep, out = _FakeEpisode(), tmp_path / "k.png"
    previous = use_renderer(None)
    try:
        path, note = render_keyframe(ep, ["a", "b"], 1, out)
        assert path is None and note.startswith("no keyframe: no renderer installed")
        use_renderer(drawing)
        path, note = render_keyframe(ep, ["a", "b"], 2, out, width=32, height=24)
        assert path == out and out.read_bytes() == b"png" and calls == [(["a", "b"], 2, 32, 24)]
        assert note.startswith("robot at the detection step 2")
        assert render_keyframe(ep, [], 0, out, renderer=no_gl) == (
            None, "no keyframe: rendering unavailable (no GL backend)")  # fmt: skip
        assert "simulator stack is not installed" in render_keyframe(ep, [], 0, out,
                                                                     renderer=missing)[1]
    finally:
        use_renderer(previous)
