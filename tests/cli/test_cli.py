"""The CLI end to end through subprocesses: synth -> train -> calibrate -> evaluate -> info."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

RAPT = [sys.executable, "-m", "rapt.cli.main"]


def rapt(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*RAPT, *map(str, args)], capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("suffix", [".npz", ".h5", ".parquet", ""], ids=["npz", "hdf5", "parquet", "csv"])
def test_train_calibrate_evaluate_in_every_format(tmp_path, suffix):
    """Each supported format goes through the whole pipeline and writes metrics JSON."""
    nominal, test, ckpt = tmp_path / f"nom{suffix}", tmp_path / f"test{suffix}", tmp_path / "ckpt"
    assert rapt("synth", nominal, "--episodes", 12, "--seconds", 4).returncode == 0
    assert rapt("synth", test, "--episodes", 16, "--seconds", 4, "--faults", "all", "--seed", 5,
                "--nominal-fraction", 0.5).returncode == 0
    masked = suffix == ".parquet"  # one format also trains with channel masking
    r = rapt("train", nominal, "--out", ckpt, "--preset", "tiny", "--max-updates", 20,
             "--objective", "forward_dynamics", *(["--channel-mask"] if masked else []))
    assert r.returncode == 0, r.stderr
    from rapt.checkpoint import Checkpoint

    assert Checkpoint.load(ckpt).model.channel_mask is masked
    r = rapt("calibrate", ckpt, nominal, "--mode", "target_far", "--target-far", 0.1)
    assert r.returncode == 0, r.stderr
    assert "upper bound" in r.stdout
    r = rapt("evaluate", ckpt, test, "--json", tmp_path / "m.json")
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "m.json").read_text())
    assert m["anomalous"] == 8 and m["nominal"] == 8 and 0.0 <= m["episode_auroc"] <= 1.0
    r = rapt("info", ckpt)
    assert r.returncode == 0 and "forward_dynamics" in r.stdout and "target_far" in r.stdout


def test_bad_input_file_gives_a_one_line_error(tmp_path):
    (tmp_path / "x.npz").write_bytes(b"not a zip")
    r = rapt("train", tmp_path / "x.npz", "--out", tmp_path / "c")
    assert r.returncode == 2
    assert "x.npz" in r.stderr and "Traceback" not in r.stderr


def test_tampered_checkpoint_is_refused(tmp_path, dynamics_dir):
    import shutil

    ck = tmp_path / "ck"
    shutil.copytree(dynamics_dir, ck)
    cal = ck / "calibration.json"
    cal.write_text(cal.read_text().replace('"k_local": 5.0', '"k_local": 50.0'))
    r = rapt("info", ck)
    assert r.returncode == 2 and "SHA-256" in r.stderr


def test_help_explains_every_command():
    r = rapt("--help")
    for cmd in ("train", "calibrate", "evaluate", "info", "demo", "sim"):
        assert cmd in r.stdout
    r = rapt("calibrate", "--help")
    assert "target_far" in r.stdout and "--no-range" in r.stdout
