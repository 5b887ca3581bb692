"""'rapt train' and 'rapt calibrate' on episode files attach a role map or a schema and fill the
envelopes from a URDF; the checkpoint's channels.json carries the limits."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytest.importorskip("urdf_parser_py")

RAPT = [sys.executable, "-m", "rapt.cli.main"]

URDF = """<robot name="osc"><link name="b"/><link name="l0"/><link name="l1"/>
  <joint name="j0_joint" type="revolute"><parent link="b"/><child link="l0"/>
    <limit lower="-3" upper="3" effort="10" velocity="9"/></joint>
  <joint name="j1_joint" type="continuous"><parent link="l0"/><child link="l1"/>
    <limit effort="10" velocity="7"/></joint>
</robot>"""


def rapt(*args) -> subprocess.CompletedProcess:
    return subprocess.run([*RAPT, *map(str, args)], capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("schema_cli")
    assert rapt("synth", d / "nom.npz", "--episodes", 10, "--seconds", 4).returncode == 0
    (d / "robot.urdf").write_text(URDF)
    roles = {"x0": {"role": "joint_pos", "joint": "j0"}, "v0": {"role": "joint_vel", "joint": "j0"},
             "x1": {"role": "joint_pos", "joint": "j1"}, "v1": {"role": "joint_vel", "joint": "j1"}}
    (d / "roles.json").write_text(json.dumps(roles))
    (d / "offsets.json").write_text(json.dumps({"j0": 0.5}))
    return d


def _channels(ckpt) -> dict:
    return {c["name"]: c for c in json.loads((ckpt / "channels.json").read_text())["channels"]}


def test_train_with_roles_and_urdf_writes_the_limits_into_the_checkpoint(files, tmp_path):
    ck = tmp_path / "ck"
    r = rapt("train", files / "nom.npz", "--out", ck, "--preset", "tiny", "--max-updates", 5,
             "--roles", files / "roles.json", "--urdf", files / "robot.urdf",
             "--joint-offsets", files / "offsets.json")
    assert r.returncode == 0, r.stderr
    ch = _channels(ck)
    assert (ch["x0"]["lo"], ch["x0"]["hi"]) == (-3.5, 2.5)  # shifted by the 0.5 offset
    assert (ch["v0"]["lo"], ch["v0"]["hi"]) == (-9.0, 9.0)
    assert (ch["v1"]["lo"], ch["v1"]["hi"]) == (-7.0, 7.0)
    assert "lo" not in ch["x1"] and ch["x1"]["role"] == "joint_pos"  # continuous: no position limit
    assert "lo" not in ch["u0"] and ch["u0"]["role"] == "other"
    assert "3 of 12 declare an envelope" in " ".join(r.stdout.split())
    cal = json.loads((ck / "calibration.json").read_text())
    assert cal["report"]["range_declared"] == 3


def test_calibrate_attaches_a_schema_file_to_an_existing_checkpoint(files, tmp_path):
    ck = tmp_path / "ck"
    assert rapt("train", files / "nom.npz", "--out", ck, "--preset", "tiny", "--max-updates", 5,
                "--no-calibrate").returncode == 0
    assert not (ck / "channels.json").exists()
    names = [f"{p}{k}" for p in "xvu" for k in range(4)]
    schema = {"channels": [{"name": n, "role": "other"} for n in names]}
    schema["channels"][0].update(lo=-2.0, hi=2.0)
    (tmp_path / "schema.json").write_text(json.dumps(schema))
    r = rapt("calibrate", ck, files / "nom.npz", "--schema", tmp_path / "schema.json")
    assert r.returncode == 0, r.stderr
    assert (_channels(ck)["x0"]["lo"], _channels(ck)["x0"]["hi"]) == (-2.0, 2.0)
    out = " ".join(r.stdout.split())
    assert "range gate: 1 channel(s) on a declared envelope" in out
    r = rapt("calibrate", ck, files / "nom.npz", "--range-undeclared", "off")
    assert r.returncode == 0, r.stderr
    out = " ".join(r.stdout.split())
    assert "0 on the observed range (0/h of the budget), 11 without a range limit" in out
    assert "range gate off on 11 channel(s)" in out and "range_undeclared='off'" in out
    r = rapt("calibrate", ck, files / "nom.npz", "--range-undeclared", "sometimes")
    assert r.returncode == 2 and "auto, on or off" in r.stderr


def test_schema_options_fail_clearly(files, tmp_path):
    # a URDF without roles: nothing to match it to
    r = rapt("train", files / "nom.npz", "--out", tmp_path / "a", "--preset", "tiny",
             "--max-updates", 2, "--urdf", files / "robot.urdf")
    assert r.returncode == 2 and "--roles" in r.stderr and "Traceback" not in r.stderr
    # a role map naming channels the data does not have
    (tmp_path / "bad.json").write_text(json.dumps({"knee": "joint_pos"}))
    r = rapt("train", files / "nom.npz", "--out", tmp_path / "b", "--preset", "tiny",
             "--max-updates", 2, "--roles", tmp_path / "bad.json")
    assert r.returncode == 2 and "knee" in r.stderr
    # a URDF none of whose joints the channels name
    (tmp_path / "other.json").write_text(json.dumps({"x0": {"role": "joint_pos", "joint": "hip"}}))
    r = rapt("train", files / "nom.npz", "--out", tmp_path / "c", "--preset", "tiny",
             "--max-updates", 2, "--roles", tmp_path / "other.json", "--urdf", files / "robot.urdf")
    assert r.returncode == 2 and "robot.urdf" in r.stderr and "'hip'" in r.stderr
