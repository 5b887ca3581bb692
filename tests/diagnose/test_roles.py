"""Physical checks find channels by declared role, never by name, and say what could not run."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

from rapt.channels import ChannelSchema
from rapt.diagnose import diagnose
from rapt.explain.physical import physical_checks

RENAME = {"q_": "dof_pos_", "dq_": "dof_vel_", "act_": "last_act_", "proj_grav_": "projected_gravity_",
          "base_ang_vel_": "imu_gyro_", "cmd_": "command_"}  # fmt: skip


def _renamed(names: list[str]) -> list[str]:
    out = []
    for n in names:
        prefix = next((p for p in RENAME if n.startswith(p)), None)
        out.append(RENAME[prefix] + n[len(prefix):] if prefix else n)
    return out


def _checks(walklog, obs, schema, action_names=None):
    _, names, actions, anames = walklog.walk()
    det = walklog.ONSET + 5
    return physical_checks(obs, schema, actions, action_names or anames, walklog.DT, det, det - 2)


def test_other_channel_names_with_a_role_map_give_the_same_checks(walklog):
    """A log whose channels use another simulator's names, declared by a role map, gets exactly
    the checks of the original names: nothing depends on a name prefix."""
    obs, names, actions, anames = walklog.walk()
    obs = obs.copy()
    obs[walklog.ONSET :, names.index("q_left_knee")] += 0.1  # something to find
    original = _checks(walklog, obs, walklog.schema(names))
    new = _renamed(names)
    roles = {m: {"role": c.role, "joint": c.joint, "axis": c.axis}
             for m, c in zip(new, walklog.schema(names).channels, strict=True) if c.role != "other"}
    renamed = _checks(walklog, obs, ChannelSchema.from_role_map(new, roles, "user role map"),
                      _renamed(anames))
    for key in ("position_velocity", "imu", "tracking", "replayed"):
        assert renamed[key] == original[key], key
    assert [r["steps"] for r in renamed["frozen"]] == [r["steps"] for r in original["frozen"]]
    assert renamed["roles"]["not_run"] == {}


def test_undeclared_roles_are_reported_and_lower_the_confidence(walklog):
    """Without a declared schema the role checks do not run, the evidence says which and why,
    and the diagnosis says its confidence is reduced (no silent fallback to names)."""
    obs, names, actions, anames = walklog.walk()
    ck = _checks(walklog, obs, ChannelSchema.unknown(names))
    assert ck["position_velocity"] is None and ck["imu"] is None and ck["tracking"] is None
    assert set(ck["roles"]["not_run"]) == {"position_velocity", "imu", "tracking"}
    assert "gyro" in ck["roles"]["missing"] and "joint_pos" in ck["roles"]["missing"]
    ev = {
        "detection": {"step": 405, "time_from_start_s": 8.1, "persistence": 1.0,
                      "gates": {"local": [], "range": [], "global": True}},
        "saliency": {"group_shares": {"legs": 1.0}}, "signatures": [], "concentration": 0.1,
        "episode": {"dt": walklog.DT}, "checks": ck,
    }  # fmt: skip
    res = diagnose(ev, model=None)
    assert res["confidence"] == "reduced"
    assert any("imu" in n and "could not run" in n for n in res["notes"])
    full = {**ev, "checks": _checks(walklog, obs, walklog.schema(names))}
    assert diagnose(full, model=None)["confidence"] == "normal"


def test_orientation_quaternion_stands_in_for_gravity(walklog):
    """A log with an orientation quaternion instead of a gravity vector still gets the IMU check,
    with the same numbers as the gravity vector it implies."""
    obs, names, actions, anames = walklog.walk()
    schema = walklog.schema(names)
    g = obs[:, [names.index(f"proj_grav_{c}") for c in "xyz"]]
    # a quaternion (w, x, y, z) whose rotation maps body-frame g to world down
    down = np.array([0.0, 0.0, -1.0])
    axis = np.cross(g, down)
    s = np.linalg.norm(axis, axis=1, keepdims=True)
    angle = np.arctan2(s[:, 0], (g * down).sum(1))
    axis = np.where(s > 1e-12, axis / np.maximum(s, 1e-12), [1.0, 0.0, 0.0])
    quat = np.c_[np.cos(angle / 2), axis * np.sin(angle / 2)[:, None]]
    keep = [j for j, n in enumerate(names) if not n.startswith("proj_grav_")]
    obs_q = np.c_[obs[:, keep], quat]
    names_q = [names[j] for j in keep] + ["quat_w", "quat_x", "quat_y", "quat_z"]
    specs = [c for c in schema.channels if c.role != "gravity"]
    roles = {c.name: {"role": c.role, "joint": c.joint, "axis": c.axis} for c in specs}
    roles |= {f"quat_{a}": {"role": "orientation", "axis": a} for a in "wxyz"}
    got = _checks(walklog, obs_q, ChannelSchema.from_role_map(names_q, roles, "quat"))
    want = _checks(walklog, obs, schema)
    assert got["imu"] is not None
    assert got["imu"]["gyro_gain"] == want["imu"]["gyro_gain"]


def test_importing_diagnose_starts_no_thread():
    """`import rapt.diagnose` leaves the process single-threaded; the worker starts on first use."""
    code = ("import threading, rapt.diagnose as d; n = threading.active_count(); "
            "f = d.diagnose_async({}, model=None); print(n, threading.active_count())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    before, after = out.stdout.split()
    assert before == "1" and after == "2", out.stderr
