"""The G1 scene: the holosoma MJCF, a floor plane named ``floor``, training torque limits.

The MJCF's foot ``<contact><pair>``s reference a geom called ``floor``, so foot friction lives in
``model.pair_friction``. Visual meshes (density 0, no contacts, every body has an explicit
inertial) are stripped unless rendering: the dynamics are identical and no STL is loaded.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from rapt._deps import require
from rapt.robots.g1 import JOINTS  # noqa: F401 (re-exported)
from rapt.sim.assets import robot_xml

PHYSICS_DT = 0.005
"""Physics step (s): 200 Hz, the policies' training rate."""
DECIMATION = 4
"""Physics steps per control step: the policies run at 50 Hz."""
CONTROL_DT = PHYSICS_DT * DECIMATION

LEG_JOINTS = tuple(range(12))

_LEG_Q0 = [-0.312, 0.0, 0.0, 0.669, -0.363, 0.0]
DEFAULT_POSE = np.array(
    _LEG_Q0 + _LEG_Q0 + [0.0, 0.0, 0.0] + [0.2, 0.2, 0.0, 0.6, 0.0, 0.0, 0.0]
    + [0.2, -0.2, 0.0, 0.6, 0.0, 0.0, 0.0]
)  # fmt: skip
"""q0 (rad), the pose actions are offsets from."""
STAND_HEIGHT = 0.793

# Floor contacts with these geoms are normal; contact of any other collision geom is a fall.
_SUPPORT_GEOMS = ("foot", "shin")


def _scene_xml(visual: bool) -> str:
    path = robot_xml()
    root = ET.parse(path).getroot()
    compiler = root.find("compiler")
    compiler.set("meshdir", str(path.parent / "meshes"))
    if not visual:
        for parent in root.iter():
            for geom in list(parent.findall("geom")):
                if geom.get("class") == "visual":
                    parent.remove(geom)
        asset = root.find("asset")
        for mesh in list(asset.findall("mesh")):
            asset.remove(mesh)
    ET.SubElement(root, "option", timestep=str(PHYSICS_DT), integrator="implicitfast")
    world = root.find("worldbody")
    floor = ET.Element("geom", name="floor", type="plane", size="0 0 0.05", rgba="0.3 0.35 0.4 1")
    world.insert(0, floor)
    if visual:
        asset = root.find("asset")
        ET.SubElement(asset, "texture", name="grid", type="2d", builtin="checker", width="512",
                      height="512", rgb1="0.25 0.3 0.35", rgb2="0.15 0.2 0.25")  # fmt: skip
        ET.SubElement(asset, "material", name="grid", texture="grid", texrepeat="8 8",
                      texuniform="true")  # fmt: skip
        floor.set("material", "grid")
        floor.attrib.pop("rgba")
        world.insert(0, ET.Element("light", pos="0 0 4", dir="0 0 -1", directional="true"))
        vis = ET.SubElement(root, "visual")
        ET.SubElement(vis, "global", offwidth="1280", offheight="720")
    return ET.tostring(root, encoding="unicode")


@dataclass
class G1:
    """A compiled G1 scene and the index maps the rest of :mod:`rapt.sim` uses.

    Attributes:
        model: the MjModel (floor + robot), torque limits widened to the training limits.
        qpos_adr / dof_adr: (29,) addresses of the policy-order joints in qpos / qvel.
        act_ids: (29,) actuator index of each joint.
        effort: (29,) torque limits (N·m).
    """

    model: object
    qpos_adr: np.ndarray
    dof_adr: np.ndarray
    act_ids: np.ndarray
    effort: np.ndarray
    pelvis: int
    torso: int
    floor: int
    fall_geoms: np.ndarray
    collision_geoms: np.ndarray


def build_g1(visual: bool = False) -> G1:
    """Compile the scene; ``visual=True`` keeps the meshes for rendering."""
    mujoco = require("mujoco", extra="sim", purpose="rapt.sim")
    model = mujoco.MjModel.from_xml_string(_scene_xml(visual))
    obj = mujoco.mjtObj
    jids = [mujoco.mj_name2id(model, obj.mjOBJ_JOINT, f"{j}_joint") for j in JOINTS]
    act = [mujoco.mj_name2id(model, obj.mjOBJ_ACTUATOR, f"{j}_joint") for j in JOINTS]
    effort = np.array([model.jnt_actfrcrange[j, 1] for j in jids])
    # The MJCF's motor ctrlrange says 88 N·m for hip roll; training used the joint limits.
    model.actuator_ctrlrange[act] = np.stack([-effort, effort], axis=1)
    model.actuator_ctrllimited[act] = 1
    floor = mujoco.mj_name2id(model, obj.mjOBJ_GEOM, "floor")
    coll, fall = [], []
    for g in range(model.ngeom):
        if g == floor or model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0:
            continue
        coll.append(g)
        name = mujoco.mj_id2name(model, obj.mjOBJ_GEOM, g) or ""
        if not any(s in name for s in _SUPPORT_GEOMS):
            fall.append(g)
    return G1(
        model=model,
        qpos_adr=np.array([model.jnt_qposadr[j] for j in jids]),
        dof_adr=np.array([model.jnt_dofadr[j] for j in jids]),
        act_ids=np.array(act),
        effort=effort,
        pelvis=mujoco.mj_name2id(model, obj.mjOBJ_BODY, "pelvis"),
        torso=mujoco.mj_name2id(model, obj.mjOBJ_BODY, "torso_link"),
        floor=floor,
        fall_geoms=np.array(fall),
        collision_geoms=np.array(coll),
    )


def lowest_point(g1: G1, data) -> float:
    """Height (m) of the lowest point of any collision geom (spheres and capsules only)."""
    m = g1.model
    low = np.inf
    for g in g1.collision_geoms:
        r = m.geom_size[g, 0]
        z = data.geom_xpos[g, 2]
        if m.geom_type[g] == 3:  # capsule: two end spheres
            half = m.geom_size[g, 1] * abs(data.geom_xmat[g].reshape(3, 3)[2, 2])
            z = z - half
        low = min(low, z - r)
    return float(low)
