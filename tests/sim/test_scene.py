"""The compiled scene: floor, torque limits, stripped meshes, policy metadata mapping."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco", reason="needs the sim extra: pip install 'rapt-monitor[sim]'")
pytest.importorskip("onnxruntime", reason="needs the sim extra: pip install 'rapt-monitor[sim]'")

from rapt.sim.assets import assets_available, install_hint  # noqa: E402

needs_assets = pytest.mark.skipif(
    not assets_available(), reason=f"holosoma assets missing; install with: {install_hint()}"
)

pytestmark = needs_assets


def test_scene_has_floor_training_torque_limits_and_no_meshes():
    """Hip roll may use 139 N·m (the MJCF motor says 88), meshes are gone, mass is 33.34 kg."""
    import mujoco

    from rapt.sim.scene import JOINTS, PHYSICS_DT, build_g1

    g1 = build_g1()
    m = g1.model
    assert m.geom(g1.floor).name == "floor"
    hip_roll = g1.act_ids[JOINTS.index("left_hip_roll")]
    assert m.actuator_ctrlrange[hip_roll, 1] == 139.0
    assert not (m.geom_type == mujoco.mjtGeom.mjGEOM_MESH).any()
    assert abs(m.body_mass.sum() - 33.34) < 0.01
    assert m.opt.timestep == PHYSICS_DT and m.nq == 36 and m.nv == 35


def test_policy_gains_mapped_by_joint_name(walker):
    """kp from the ONNX metadata follows the joint: hip roll and knee are the stiff ones."""
    from rapt.sim.scene import JOINTS

    kp = dict(zip(JOINTS, walker.policy.kp, strict=True))
    assert np.isclose(kp["left_knee"], 99.098427777)
    assert np.isclose(kp["right_hip_roll"], 99.098427777)
    assert np.isclose(kp["left_wrist_pitch"], 16.778327481)


def test_dance_reference_is_read_from_the_onnx_graph(dancer):
    """The PPO dance clip has 6574 frames of 29 joint positions and torso orientations."""
    p = dancer.policy
    assert p.ref_q.shape == (6574, 29) and p.ref_quat.shape == (6574, 4)
    assert np.allclose(np.linalg.norm(p.ref_quat, axis=1), 1.0, atol=1e-4)
