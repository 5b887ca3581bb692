"""The G1 scene: a G1 MJCF, a floor plane named ``floor``, training torque limits.

Two robot models (``build_g1(model=...)``):

- ``holosoma`` (default): the policies' own sim2sim MJCF. Its foot ``<contact><pair>``s reference
  a geom called ``floor``, so foot friction lives in ``model.pair_friction``.
- ``mjlab``: mjlab's G1 MJCF. It has no actuators and no armature in the XML; they come from the
  numbers in mjlab's ``g1_constants.py`` (read as text, never imported). Its feet are 7 capsules per
  side colliding with the floor dynamically (condim 3, friction 0.6, the other collision geoms
  condim 1, as mjlab configures them); the foot friction is carried by the floor geom (the feet
  get friction 0, MuJoCo takes the larger of the two), so floor-friction randomisation and
  faults act on the feet of both models.

Visual meshes (density 0, no contacts, every body has an explicit inertial) are stripped unless
rendering: the dynamics are identical and no STL is loaded.
"""

from __future__ import annotations

import ast
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rapt._deps import require
from rapt.errors import ConfigError
from rapt.robots.g1 import JOINTS  # noqa: F401 (re-exported)
from rapt.sim.assets import ROBOT_MODELS, check_choice, mjlab_robot_files, robot_xml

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
# (holosoma: *_foot*_collision, *_shin; mjlab: *_foot*_collision, *_shin_collision and the
# *_linkage_brace_collision capsule at the lower end of the shin.)
_SUPPORT_GEOMS = ("foot", "shin", "linkage_brace")

MJLAB_FOOT_FRICTION = 0.6
"""mjlab's foot-floor friction (holosoma's foot pairs use 0.8)."""
_MJLAB_FOOT = re.compile(r"(left|right)_foot[1-7]_collision")


def _strip_visual(root: ET.Element) -> None:
    for parent in root.iter():
        for geom in list(parent.findall("geom")):
            if geom.get("class") == "visual":
                parent.remove(geom)
    asset = root.find("asset")
    for mesh in list(asset.findall("mesh")):
        asset.remove(mesh)


def _scene_xml(visual: bool, model: str = "holosoma") -> str:
    if model == "mjlab":
        path, constants = mjlab_robot_files()
        root = ET.parse(path).getroot()
        _mjlab_robot(root, mjlab_actuators(constants))
        meshdir = path.parent / "assets"
    else:
        path = robot_xml()
        root = ET.parse(path).getroot()
        meshdir = path.parent / "meshes"
    compiler = root.find("compiler")
    compiler.set("meshdir", str(meshdir))
    if not visual:
        _strip_visual(root)
    ET.SubElement(root, "option", timestep=str(PHYSICS_DT), integrator="implicitfast")
    world = root.find("worldbody")
    floor = ET.Element("geom", name="floor", type="plane", size="0 0 0.05", rgba="0.3 0.35 0.4 1")
    if model == "mjlab":
        floor.set("friction", f"{MJLAB_FOOT_FRICTION} 0.005 0.0001")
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
    robot_model: str = field(default="holosoma")
    """Which MJCF the scene was built from (see :data:`rapt.sim.assets.ROBOT_MODELS`)."""


def build_g1(visual: bool = False, model: str = "holosoma") -> G1:
    """Compile the scene; ``visual=True`` keeps the meshes for rendering.

    ``model``: ``holosoma`` (default, the policies' sim2sim MJCF) or ``mjlab`` (mjlab's G1 MJCF
    with the actuator constants of its ``g1_constants.py``; needs ``rapt sim install-assets``).
    """
    check_choice("robot model", model, ROBOT_MODELS)
    robot_model = model
    mujoco = require("mujoco", extra="sim", purpose="rapt.sim")
    model = mujoco.MjModel.from_xml_string(_scene_xml(visual, robot_model))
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
        robot_model=robot_model,
    )


# ---- mjlab's G1: actuator constants read from the text of g1_constants.py -------------------


@dataclass(frozen=True)
class ActuatorGroup:
    """One actuator class of mjlab's G1: the joints it drives (regular expressions) and its
    effort limit (N·m) and armature (reflected rotor inertia, kg·m²)."""

    patterns: tuple[str, ...]
    effort: float
    armature: float
    damping: float = 0.0
    """Passive joint damping (``viscous_damping``; g1_constants.py sets none)."""
    frictionloss: float = 0.0
    """Joint dry friction (g1_constants.py sets none; holosoma's MJCF has 0.1)."""


def _two_stage_planetary(rotor: tuple, gears: tuple) -> float:
    """Rotor inertia reflected through a two-stage planetary gearbox (first stage ratio 1):
    J0·(n1·n2)² + J1·n2² + J2."""
    return rotor[0] * (gears[1] * gears[2]) ** 2 + rotor[1] * gears[2] ** 2 + rotor[2]


class _ConstantsReader:
    """Evaluates the numeric assignments of ``g1_constants.py`` from its syntax tree.

    Only literals, arithmetic, tuples, names assigned earlier, attribute access on the two
    config constructors and the reflected-inertia helper are understood; anything else
    (paths, imports, loops) is skipped. Nothing from mjlab is imported or executed.
    """

    _OPS = {ast.Add: float.__add__, ast.Sub: float.__sub__, ast.Mult: float.__mul__,
            ast.Div: float.__truediv__, ast.Pow: float.__pow__}  # fmt: skip

    def __init__(self, text: str):
        self.names: dict[str, object] = {}
        for node in ast.parse(text).body:
            target = node.targets[0] if isinstance(node, ast.Assign) else (
                node.target if isinstance(node, ast.AnnAssign) else None)  # fmt: skip
            if not isinstance(target, ast.Name) or node.value is None:
                continue
            try:
                self.names[target.id] = self.eval(node.value)
            except _Unsupported:
                pass

    def eval(self, n: ast.AST):
        if isinstance(n, ast.Constant) and isinstance(n.value, (int, float, str)):
            return float(n.value) if isinstance(n.value, int) else n.value
        if isinstance(n, ast.Tuple):
            return tuple(self.eval(e) for e in n.elts)
        if isinstance(n, ast.Name) and n.id in self.names:
            return self.names[n.id]
        if isinstance(n, ast.UnaryOp) and isinstance(n.op, ast.USub):
            return -self.eval(n.operand)
        if isinstance(n, ast.BinOp) and type(n.op) in self._OPS:
            a, b = self.eval(n.left), self.eval(n.right)
            if isinstance(a, float) and isinstance(b, float):
                return self._OPS[type(n.op)](a, b)
        if isinstance(n, ast.Attribute):
            obj = self.eval(n.value)
            if isinstance(obj, dict) and n.attr in obj:
                return obj[n.attr]
        if isinstance(n, ast.Call) and isinstance(n.func, ast.Name):
            name = n.func.id
            if name == "reflected_inertia_from_two_stage_planetary" and len(n.args) == 2:
                return _two_stage_planetary(self.eval(n.args[0]), self.eval(n.args[1]))
            if name in ("ElectricActuator", "BuiltinPositionActuatorCfg") and not n.args:
                return {"kind": name} | {k.arg: self.eval(k.value) for k in n.keywords}
        raise _Unsupported


class _Unsupported(Exception):
    pass


def mjlab_actuators(constants: str | Path) -> dict[str, ActuatorGroup]:
    """Effort limit and armature per joint (``*_joint`` names) from mjlab's ``g1_constants.py``.

    Raises:
        ConfigError: a policy joint is matched by no actuator class, or by more than one.
    """
    reader = _ConstantsReader(Path(constants).read_text())
    groups = []
    for value in reader.names.values():
        if isinstance(value, dict) and value.get("kind") == "BuiltinPositionActuatorCfg":
            names = value["target_names_expr"]
            groups.append(ActuatorGroup(
                patterns=(names,) if isinstance(names, str) else tuple(names),
                effort=float(value["effort_limit"]),
                armature=float(value["armature"]), damping=float(value.get("viscous_damping", 0.0)),
                frictionloss=float(value.get("frictionloss", 0.0)),
            ))  # fmt: skip
    out = {}
    for j in JOINTS:
        name = f"{j}_joint"
        hits = [g for g in groups if any(re.fullmatch(p, name) for p in g.patterns)]
        if len(hits) != 1:
            raise ConfigError(
                f"{constants}: joint {name} matches {len(hits)} actuator classes (expected 1); "
                "a different mjlab version? install mjlab==1.6.0 (rapt sim install-assets)"
            )
        out[name] = hits[0]
    return out


def _mjlab_robot(root: ET.Element, actuators: dict[str, ActuatorGroup]) -> None:
    """Write actuators, armature and mjlab's collision settings into its G1 MJCF tree."""
    joints = {j.get("name"): j for j in root.iter("joint")}
    act = root.find("actuator")
    if act is None:
        act = ET.SubElement(root, "actuator")
    for name, g in actuators.items():
        j = joints[name]
        j.set("armature", repr(g.armature))
        j.set("actuatorfrcrange", f"{-g.effort!r} {g.effort!r}")
        if g.damping:
            j.set("damping", repr(g.damping))
        if g.frictionloss:
            j.set("frictionloss", repr(g.frictionloss))
        ET.SubElement(act, "motor", name=name, joint=name, ctrlrange=f"{-g.effort!r} {g.effort!r}")
    for geom in root.iter("geom"):
        name = geom.get("name") or ""
        if _MJLAB_FOOT.fullmatch(name):
            geom.set("condim", "3")
            geom.set("friction", "0 0.005 0.0001")  # the floor carries the foot friction
        elif name.endswith("_collision"):
            geom.set("condim", "1")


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
