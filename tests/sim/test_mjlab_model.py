"""The second G1 model (mjlab's MJCF): compiles with all 29 joints mapped and the policies run on it."""

from __future__ import annotations

import numpy as np
import pytest

from rapt.errors import ConfigError

pytest.importorskip("mujoco", reason="needs the sim extra: pip install 'rapt-monitor[sim]'")
pytest.importorskip("onnxruntime", reason="needs the sim extra: pip install 'rapt-monitor[sim]'")

from rapt.sim.assets import assets_available, install_hint, mjlab_available  # noqa: E402
from rapt.sim.scene import JOINTS, build_g1, mjlab_actuators  # noqa: E402

needs_mjlab = pytest.mark.skipif(
    not (mjlab_available() and assets_available()),
    reason=f"mjlab or holosoma wheels missing; install with: {install_hint()} "
    "(or: rapt sim install-assets)",
)


def test_constants_are_read_from_text_without_importing(tmp_path):
    """The reader evaluates the numeric config (reflected inertia, x2 linkages) from source text."""
    src = tmp_path / "g1_constants.py"
    src.write_text(
        "from mjlab.actuator import BuiltinPositionActuatorCfg\n"
        "ROT = (1e-4, 1e-5, 2e-5)\nGEARS = (1, 4, 1 + (6 / 2))\n"
        "ARM = reflected_inertia_from_two_stage_planetary(ROT, GEARS)\n"
        "MOTOR = ElectricActuator(reflected_inertia=ARM, velocity_limit=30.0, effort_limit=25.0)\n"
        "LEGS = BuiltinPositionActuatorCfg(target_names_expr=('.*_(hip|knee|ankle)_.*',),"
        " effort_limit=MOTOR.effort_limit * 2, armature=MOTOR.reflected_inertia)\n"
        "REST = BuiltinPositionActuatorCfg(target_names_expr=('waist_.*', '.*_(shoulder|elbow|wrist)_.*'),"
        " effort_limit=5, armature=ARM, frictionloss=0.2)\n"
        "G1_XML = MJLAB_SRC_PATH / 'g1.xml'\n"
    )
    acts = mjlab_actuators(src)
    assert list(acts) == [f"{j}_joint" for j in JOINTS]
    arm = 1e-4 * (4 * 4) ** 2 + 1e-5 * 4**2 + 2e-5
    knee, wrist = acts["left_knee_joint"], acts["right_wrist_yaw_joint"]
    assert knee.effort == 50.0 and knee.armature == pytest.approx(arm)
    assert wrist.effort == 5.0 and wrist.frictionloss == 0.2

    src.write_text(src.read_text().replace("'waist_.*', ", ""))
    with pytest.raises(ConfigError, match="waist_yaw_joint matches 0 actuator classes"):
        mjlab_actuators(src)


def test_unknown_robot_model_is_named():
    with pytest.raises(ConfigError, match=r"unknown robot model 'mujoco'; known: holosoma, mjlab"):
        build_g1(model="mujoco")


@needs_mjlab
def test_mjlab_scene_maps_the_29_joints_and_the_feet():
    """Actuators, limits and armature from g1_constants.py; feet are support geoms; a floor."""
    import mujoco

    g1, ref = build_g1(model="mjlab"), build_g1()
    m = g1.model
    assert g1.robot_model == "mjlab" and m.nu == 29 and m.nq == 36 and m.nv == 35
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in g1.act_ids]
    assert names == [f"{j}_joint" for j in JOINTS]
    np.testing.assert_array_equal(g1.effort, ref.effort)  # the training limits, hip roll 139
    np.testing.assert_array_equal(m.actuator_ctrlrange[g1.act_ids, 1], g1.effort)
    # The same motors: mjlab's reflected inertias equal holosoma's armature to 5 digits.
    np.testing.assert_allclose(m.dof_armature[g1.dof_adr], ref.model.dof_armature[ref.dof_adr],
                               rtol=1e-4)  # fmt: skip
    assert m.body_mass.sum() == pytest.approx(ref.model.body_mass.sum(), abs=0.01)
    assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g1.floor) == "floor"
    support = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
               for g in set(g1.collision_geoms) - set(g1.fall_geoms)}  # fmt: skip
    assert {f"{s}_foot{k}_collision" for s in ("left", "right") for k in range(1, 8)} <= support
    assert "pelvis_collision" not in support and "torso_collision" not in support
    assert m.npair == 0 and m.geom_condim[g1.floor] == 3


@needs_mjlab
def test_policies_run_on_the_mjlab_model():
    """A short walk and a short dance on the mjlab model: full length, upright, recorded as such."""
    from rapt.sim.rollout import Simulator

    for task in ("velocity", "dance"):
        rec = Simulator(task, "ppo", robot_model="mjlab").run(3, seconds=2.0)
        assert rec.fall_step == -1 and rec.obs.shape[0] == 100
        assert rec.meta["robot_model"] == "mjlab"
        assert np.isfinite(rec.obs).all() and rec.base_state[-1, 2] > 0.5
