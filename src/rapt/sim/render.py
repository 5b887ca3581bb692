"""Offscreen rendering of one episode: an MP4 (through ffmpeg) or PNG keyframes.

Software rendering works without a GPU: ``MUJOCO_GL=osmesa`` with Debian's ``libosmesa6`` (set
here unless the caller chose a backend, so import this module before anything imports mujoco).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "osmesa")

import shutil  # noqa: E402
import struct  # noqa: E402
import subprocess  # noqa: E402
import zlib  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from rapt.errors import ConfigError, MissingDependencyError  # noqa: E402
from rapt.sim.rollout import EpisodeRecord, Simulator  # noqa: E402
from rapt.sim.scene import CONTROL_DT  # noqa: E402


def write_png(path: str | os.PathLike, rgb: np.ndarray) -> None:
    """Write an (H, W, 3) uint8 image as a PNG (no imaging library needed)."""
    h, w, _ = rgb.shape
    raw = b"".join(b"\x00" + rgb[y].tobytes() for y in range(h))

    def chunk(tag: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + tag + body + struct.pack(">I", zlib.crc32(tag + body))

    header = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw, 6))
    Path(path).write_bytes(png + chunk(b"IEND", b""))


def _ffmpeg() -> str:
    exe = shutil.which("ffmpeg")
    if exe:
        return exe
    try:
        import imageio_ffmpeg

        return imageio_ffmpeg.get_ffmpeg_exe()
    except ImportError:
        raise MissingDependencyError(
            "writing an MP4 needs ffmpeg: apt-get install ffmpeg (or pip install imageio-ffmpeg); "
            "or give --out a directory to get PNG keyframes instead"
        ) from None


class _Camera:
    """A tracking camera looking at the pelvis from the front-left, and the renderer."""

    def __init__(self, width: int, height: int):
        import mujoco

        from rapt.sim.scene import build_g1

        self.mujoco = mujoco
        self.model = build_g1(visual=True).model  # meshes only for the pictures
        self.data = mujoco.MjData(self.model)
        try:
            self.renderer = mujoco.Renderer(self.model, height=height, width=width)
        except Exception as exc:  # no GL backend: say which and how to get one
            backend = os.environ.get("MUJOCO_GL", "")
            raise MissingDependencyError(
                f"offscreen rendering failed with MUJOCO_GL={backend!r} ({exc}); install Debian's "
                "libosmesa6 (apt-get install libosmesa6) and set MUJOCO_GL=osmesa, or use "
                "MUJOCO_GL=egl where an EGL driver exists"
            ) from exc
        self.cam = mujoco.MjvCamera()
        self.cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        self.cam.trackbodyid = 1
        self.cam.distance, self.cam.azimuth, self.cam.elevation = 3.0, 135.0, -15.0

    def frame(self, qpos: np.ndarray) -> np.ndarray:
        """Render the robot at ``qpos``; software GL is slow, so no shadows or reflections."""
        mj = self.mujoco
        self.data.qpos[:] = qpos
        mj.mj_forward(self.model, self.data)
        self.renderer.update_scene(self.data, camera=self.cam)
        self.renderer.scene.flags[mj.mjtRndFlag.mjRND_SHADOW] = 0
        self.renderer.scene.flags[mj.mjtRndFlag.mjRND_REFLECTION] = 0
        return self.renderer.render().copy()

    def close(self) -> None:
        self.renderer.close()


class G1Keyframe:
    """The G1 at one recorded step of a simulator episode: the keyframe renderer of
    ``rapt explain`` (a :class:`rapt.explain.keyframe.KeyframeRenderer`).

    The pose is rebuilt from the episode's recorded base state and clean observation
    (:func:`rapt.explain.keyframe.recorded_qpos`); one camera per picture, closed after it.
    """

    def __call__(self, ep, dim_names: list[str], step: int, path: Path, width: int,
                 height: int) -> None:  # fmt: skip
        import mujoco  # noqa: F401 - an ImportError here: the sim extra is not installed

        from rapt.explain.keyframe import RenderingUnavailable, recorded_qpos
        from rapt.sim.scene import DEFAULT_POSE, JOINTS

        try:
            camera = _Camera(width, height)
        except Exception as exc:  # no GL backend, missing meshes or assets
            raise RenderingUnavailable(str(exc)) from exc
        try:
            m, mj = camera.model, camera.mujoco
            adr = [m.jnt_qposadr[mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, f"{j}_joint")]
                   for j in JOINTS]  # fmt: skip
            qpos = recorded_qpos(ep.extras["base_state"][step], ep.extras["obs_clean"][step],
                                 list(dim_names), list(JOINTS), DEFAULT_POSE, np.array(adr), m.nq)
            write_png(path, camera.frame(qpos))
        finally:
            camera.close()


def play_episode(
    out: str | os.PathLike,
    task: str = "velocity",
    policy: str = "ppo",
    seconds: float = 10.0,
    fault: str | None = None,
    severity: float | None = None,
    onset_s: float | None = None,
    seed: int = 0,
    fps: int = 15,
    keyframes: int = 8,
    width: int = 480,
    height: int = 360,
) -> tuple[EpisodeRecord, list[Path]]:
    """Run one episode and render it: ``out`` ending in ``.mp4`` gives a video, else a directory
    of ``keyframes`` evenly spaced PNGs (plus the onset and fall frames when there are any).

    The episode is simulated first (meshes stripped, full speed) and its states rendered after.
    """
    out = Path(out)
    if not 1 <= fps <= 50:
        raise ConfigError(f"fps={fps} must be in [1, 50] (the control rate is 50 Hz)")
    video = out.suffix.lower() == ".mp4"
    if out.suffix and not video:
        raise ConfigError(f"--out {out}: use a .mp4 file or a directory for PNG keyframes")
    ffmpeg = _ffmpeg() if video else None
    sim = Simulator(task, policy)
    states: list[np.ndarray] = []
    onset = None if onset_s is None else int(round(onset_s / CONTROL_DT))
    rec = sim.run(seed, seconds, fault=fault, onset=onset, severity=severity, stop_on_fall=False,
                  on_step=lambda info: states.append(info.data.qpos.copy()))  # fmt: skip
    camera = _Camera(width, height)
    try:
        if video:
            stride = max(1, round(1 / (fps * CONTROL_DT)))
            frames = [camera.frame(q) for q in states[::stride]]
            return rec, [_write_mp4(ffmpeg, out, frames, fps=round(1 / (stride * CONTROL_DT)))]
        picks = set(np.linspace(0, len(states) - 1, max(keyframes, 1)).round().astype(int).tolist())
        picks |= {t for t in (rec.onset, rec.fall_step) if 0 <= t < len(states)}
        out.mkdir(parents=True, exist_ok=True)
        files = []
        for t in sorted(picks):
            path = out / f"frame_{t * CONTROL_DT:06.2f}s.png"
            write_png(path, camera.frame(states[t]))
            files.append(path)
        return rec, files
    finally:
        camera.close()


def _write_mp4(ffmpeg: str, out: Path, frames: list[np.ndarray], fps: int) -> Path:
    h, w, _ = frames[0].shape
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.tmp.mp4")
    cmd = [ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
           "-s", f"{w}x{h}", "-r", str(fps), "-i", "-", "-pix_fmt", "yuv420p",
           "-vcodec", "libx264", str(tmp)]  # fmt: skip
    proc = subprocess.run(cmd, input=b"".join(f.tobytes() for f in frames), capture_output=True)
    if proc.returncode != 0:
        tmp.unlink(missing_ok=True)
        raise RuntimeError(f"ffmpeg failed ({proc.returncode}): {proc.stderr.decode()[-400:]}")
    os.replace(tmp, out)
    return out
