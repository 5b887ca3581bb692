"""Drift groups come from the checkpoint's channel schema only, never from the channel names."""

from __future__ import annotations

import pytest

from rapt.channels import ChannelSchema
from rapt.checkpoint import Checkpoint
from rapt.data.synthetic import generate_oscillators
from rapt.robot_io.csv_log import write_csv_log
from rapt.robot_io.drift import drift_report
from rapt.robot_io.score import load_log


@pytest.fixture(scope="module")
def osc_log(osc_ckpt_dir, tmp_path_factory):
    ckpt = Checkpoint.load(osc_ckpt_dir)
    out = tmp_path_factory.mktemp("drift") / "log.csv"
    path = write_csv_log(generate_oscillators(1, 12.0, seed=9), out)
    return ckpt, load_log(path, ckpt, None)


def test_a_checkpoint_without_a_schema_has_one_unknown_group(osc_log):
    """Undeclared channels are all ``unknown``: no body part or kind is read from x0 / v0 / u0."""
    ckpt, log = osc_log
    assert ckpt.channels is None
    rep = drift_report(ckpt, log, window_s=2.0)
    assert list(rep["groups"]) == ["unknown"] and rep["groups"]["unknown"]["dims"] == 12


def test_a_role_map_gives_the_drift_groups(osc_log):
    """A role map that declares body parts and roles gives those groups, subdivided by role."""
    ckpt, log = osc_log
    names = ckpt.dim_names
    roles = {n: {"role": "joint_pos", "group": "left_leg"} for n in names if n.startswith("x")}
    roles |= {n: {"role": "joint_vel", "group": "left_leg"} for n in names if n.startswith("v")}
    declared = ckpt.with_channels(ChannelSchema.from_role_map(names, roles, "test role map"))
    g = drift_report(declared, log, window_s=2.0)["groups"]
    assert set(g) == {"left_leg", "left_leg/joint_pos", "left_leg/joint_vel", "unknown"}
    assert g["left_leg"]["dims"] == 8 and g["left_leg/joint_pos"]["dims"] == 4
    assert g["unknown"]["dims"] == 4
