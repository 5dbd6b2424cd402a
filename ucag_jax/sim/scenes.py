"""Tabletop scenes, one per embodiment, composed from the robot MJCFs with ``mujoco.MjSpec``.

Each scene is a floor plane, a table (box), the robot attached under the name
prefix ``"robot/"``, a few coloured free objects built from boxes and capsules
only (cubes, a bread loaf, plates, a tray, an open box), flat target regions
(visual only), one fixed third-person camera and, for the human hand, an
egocentric camera on a mocap body. :func:`build_all` writes them to
``assets/scenes/<embodiment>_table.xml`` (open them in the MuJoCo viewer);
:func:`get_scene` loads from there.

>>> from ucag_jax.sim import scenes
>>> s = scenes.get_scene("panda")
>>> s.objects
('cube_red', 'cube_green', 'plate_blue', 'plate_yellow', 'bread')
>>> s.cameras
('front', 'robot/wrist_cam')

World frame: z up, the floor at z = 0, the table top at ``TABLE_TOP_Z``. Scenes
of one task family share the table, the objects and their world-frame
workspace (panda and human_hand; aloha and arx), so task layouts transfer.

* single arm / human hand: the robot base (or the operator) at x = -0.45,
  facing +x; "left" is +y (the robot's left).
* bimanual: the rig origin (``robot/base``) at the table-top centre; +x from
  the left arm to the right arm; the operator side is -y.
* humanoid: the pelvis at x = -0.35, facing +x, at table-top height; left is +y.

Collisions (only the pairs tasks need; robot links never collide):

======================  =======  ===========  ===============================
geom                    contype  conaffinity  touches
======================  =======  ===========  ===============================
robot pads (robot MJCF)   2        1          table, objects
table top                 1        0          pads, objects' solid geoms
floor                     8        0          objects' solid geoms
object, solid             5        13         pads, table, floor, objects
object, upper (walls)     5        4          pads, objects
visual (rims, regions)    0        0          nothing
======================  =======  ===========  ===============================

Pairs of "container" objects (plates, tray, box) are excluded from each other
(``<exclude>``): layouts keep them apart and no task stacks them.

Physics (chosen for stable friction grasps; C MuJoCo and MJX read the same
model). ``timestep`` 5 ms, ``implicitfast`` (joint damping implicit), Newton
solver with ``iterations`` 10 / ``ls_iterations`` 8 (MuJoCo Playground's Panda
uses 5/8, its ALOHA 8-10), pyramidal friction cones with ``impratio`` 5 (stiffer
tangential than normal contact: a pinch grasp does not creep), condim 4 on
finger pads (torsional friction) and 3 on objects, friction 1.5 on pads and 1.0
on objects. Measured on the panda pinch-and-lift (``tests/test_scenes.py``):
pyramidal cones hold the cube for impratio 1-10 and 5 or 10 iterations (slip
< 2 mm over a 15 cm lift); elliptic cones with impratio >= 5 ejected it.
Grasps are pure friction contacts: there are no welds and nothing is teleported.
Control runs at ``CONTROL_HZ`` = 20 Hz: ``N_SUBSTEPS`` = 10 physics steps per
control step. MJX reads the custom numerics ``max_geom_pairs`` and
``max_contact_points`` (per collision function / per condim group), which
bound its contact count; C MuJoCo ignores them.

Cameras: intrinsics follow :func:`ucag_jax.geometry.intrinsics_from_fovy`
(``f = 0.5 S / tan(fovy / 2)`` for an S x S image, principal point at the
centre); :data:`FRONT_FOVY_DEG`, :data:`EGO_FOVY_DEG`; the robots' own cameras
keep the fovy of their MJCF (panda wrist 70 deg, gr1 head 60 deg, aloha/arx
wrists 58 deg). The egocentric camera's frame IS its mocap body's frame
(MuJoCo camera convention: -z forward, +y up): set ``data.mocap_pos`` /
``data.mocap_quat`` to move it (:func:`look_at_quat` makes the quaternion).
"""

from __future__ import annotations

import dataclasses
import functools
import pathlib
from typing import Iterable, Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from ucag_jax import _pytree
from ucag_jax import embodiments
from ucag_jax import kinematics

SCENES_DIR = pathlib.Path(__file__).resolve().parents[2] / "assets" / "scenes"
ROBOT_PREFIX = "robot/"

TABLE_TOP_Z = 0.75  # m, every scene
TIMESTEP = 0.005  # s
N_SUBSTEPS = 10
CONTROL_HZ = 20.0
CONTROL_DT = TIMESTEP * N_SUBSTEPS  # 0.05 s
FRONT_FOVY_DEG = 45.0
EGO_FOVY_DEG = 70.0
MAX_GEOM_PAIRS = 24  # MJX: pairs kept per collision function (nearest first)
MAX_CONTACT_POINTS = 64  # MJX: contacts kept per condim group (deepest first)

# Collision classes (see the module docstring).
_TABLE = (1, 0)
_FLOOR = (8, 0)
_SOLID = (5, 13)
_UPPER = (5, 4)
_VISUAL = (0, 0)
_OBJ_FRICTION = (1.0, 0.005, 0.0001)
_OBJ_CONDIM = 3

_BOX = mujoco.mjtGeom.mjGEOM_BOX
_CAPSULE = mujoco.mjtGeom.mjGEOM_CAPSULE
_PLANE = mujoco.mjtGeom.mjGEOM_PLANE
_CONTAINERS = ("plate", "tray", "box")

# ---- objects ------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class ObjectInfo:
  """A free object of a scene (one body, one freejoint, both named ``name``).

  The body origin is the centre of the object's bounding box, axis-aligned in
  the body frame, so an upright object rests on a surface at height ``h`` with
  its origin at ``h + half_extents[2]``.

  Attributes:
    name: body and freejoint name, e.g. ``"cube_red"``.
    kind: ``"cube" | "plate" | "bread" | "tray" | "box" | "carton"``.
    colour: colour word used in instructions (``None`` for bread, tray, box).
    half_extents: ``(3,)`` bounding-box half sizes in the body frame (m).
    support_z: height above the body origin of the surface things rest on
      (plate and tray top, box floor) (m).
    inner_half: ``(2,)`` half sizes (x, y, body frame) of the area inside
      which something counts as on / in this object (m).
    wall_top_z: height above the body origin of the box rim (m; = support_z
      for flat objects).
    mass: kg.
    handles: body-frame points where a gripper takes the object (the tray's
      two handle walls, -x end first); empty for other objects.
  """

  name: str
  kind: str
  colour: str | None
  half_extents: tuple[float, float, float]
  support_z: float
  inner_half: tuple[float, float]
  wall_top_z: float
  mass: float
  handles: tuple[tuple[float, float, float], ...] = ()

  @property
  def rest_z(self) -> float:
    """Origin height above a supporting surface when the object rests upright (m)."""
    return self.half_extents[2]


@dataclasses.dataclass(frozen=True)
class _Geom:
  type: int
  size: tuple[float, ...]
  pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
  quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
  role: str = "solid"  # "solid" | "upper" | "visual"
  material: str = ""


@dataclasses.dataclass(frozen=True)
class _ObjectSpec:
  info: ObjectInfo
  geoms: tuple[_Geom, ...]


_COLOURS = {  # rgba of the object materials
    "red": (0.85, 0.12, 0.10, 1.0), "green": (0.15, 0.65, 0.20, 1.0), "blue": (0.15, 0.30, 0.85, 1.0),
    "yellow": (0.95, 0.80, 0.15, 1.0), "white": (0.92, 0.92, 0.90, 1.0), "orange": (0.95, 0.50, 0.10, 1.0),
}
_MATERIALS = {
    "floor": (0.35, 0.36, 0.38, 1.0), "table": (0.62, 0.47, 0.33, 1.0), "table_leg": (0.3, 0.25, 0.2, 1.0),
    "bread_crust": (0.72, 0.45, 0.20, 1.0), "bread_top": (0.60, 0.34, 0.14, 1.0),
    "tray": (0.25, 0.35, 0.45, 1.0), "box": (0.70, 0.55, 0.35, 1.0), "carton": (0.95, 0.95, 0.95, 1.0),
    "carton_band": (0.20, 0.45, 0.85, 1.0), "region": (0.82, 0.80, 0.72, 1.0),
    **{f"obj_{c}": rgba for c, rgba in _COLOURS.items()},
}


def _cube(name: str, colour: str, half: float = 0.02, mass: float = 0.05) -> _ObjectSpec:
  info = ObjectInfo(name, "cube", colour, (half, half, half), half, (half, half), half, mass)
  return _ObjectSpec(info, (_Geom(_BOX, (half, half, half), material=f"obj_{colour}"),))


def _plate(name: str, colour: str, half_xy: float = 0.065, half_z: float = 0.005,
           mass: float = 0.15) -> _ObjectSpec:
  """A flat square plate: one colliding slab plus a low visual rim."""
  rim_t, rim_h = 0.004, 0.003
  info = ObjectInfo(name, "plate", colour, (half_xy, half_xy, half_z), half_z,
                    (half_xy - 0.005, half_xy - 0.005), half_z, mass)
  mat = f"obj_{colour}"
  geoms = [_Geom(_BOX, (half_xy, half_xy, half_z), material=mat)]
  for sx, sy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
    size = (rim_t, half_xy, rim_h) if sx else (half_xy, rim_t, rim_h)
    geoms.append(_Geom(_BOX, size, (sx * (half_xy - rim_t), sy * (half_xy - rim_t), half_z + rim_h - 0.001),
                       role="visual", material=mat))
  return _ObjectSpec(info, tuple(geoms))


def _bread(name: str = "bread", mass: float = 0.08,
           half: tuple[float, float, float] = (0.07, 0.032, 0.03)) -> _ObjectSpec:
  """A loaf: a flat-bottomed box with a capsule crust along x (no rolling); ``half`` (3,) its
  half extents (the crust radius is ``half[1] - 0.004``, the box up to 4 mm above its axis)."""
  hx, hy, hz = half
  r = hy - 0.004
  box_hz = 0.5 * (2 * hz - r + 0.004)
  geoms = (
      _Geom(_BOX, (hx, hy, box_hz), (0.0, 0.0, -hz + box_hz), material="bread_crust"),
      _Geom(_CAPSULE, (r, hx - r), (0.0, 0.0, hz - r), (0.70710678, 0.0, 0.70710678, 0.0),
            material="bread_top"),
  )
  info = ObjectInfo(name, "bread", None, (hx, hy, hz), hz, (hx, hy), hz, mass)
  return _ObjectSpec(info, geoms)


def _carton(name: str = "carton", mass: float = 0.12,
            half: tuple[float, float, float] = (0.028, 0.028, 0.05)) -> _ObjectSpec:
  """A milk carton: a box; ``half`` (3,) its half extents."""
  hx, hy, hz = half
  geoms = (_Geom(_BOX, (hx, hy, hz), material="carton"),
           _Geom(_BOX, (hx + 0.0005, hy + 0.0005, 0.012), (0, 0, 0.01), role="visual", material="carton_band"))
  return _ObjectSpec(ObjectInfo(name, "carton", None, (hx, hy, hz), hz, (hx, hy), hz, mass), geoms)


def _tray(name: str = "tray", half_xy: tuple[float, float] = (0.16, 0.11), mass: float = 0.3) -> _ObjectSpec:
  """A flat tray with a vertical handle wall at each x end (grasped from above)."""
  hx, hy = half_xy
  base_hz, handle_t, handle_hz = 0.006, 0.012, 0.02
  geoms = [_Geom(_BOX, (hx, hy, base_hz), (0.0, 0.0, -handle_hz + base_hz), material="tray")]
  for s in (1, -1):
    geoms.append(_Geom(_BOX, (handle_t, 0.6 * hy, handle_hz - base_hz),
                       (s * (hx - handle_t), 0.0, base_hz), role="upper", material="tray"))
  for s in (1, -1):  # low side rims, visual only
    geoms.append(_Geom(_BOX, (hx - 2 * handle_t, 0.004, 0.004),
                       (0.0, s * (hy - 0.004), -handle_hz + 2 * base_hz + 0.003), role="visual", material="tray"))
  support = -handle_hz + 2 * base_hz
  handles = ((-(hx - handle_t), 0.0, base_hz), (hx - handle_t, 0.0, base_hz))
  info = ObjectInfo(name, "tray", None, (hx, hy, handle_hz), support, (hx - 2 * handle_t - 0.005, hy - 0.01),
                    support, mass, handles)
  return _ObjectSpec(info, tuple(geoms))


def _open_box(name: str = "box", half: tuple[float, float, float] = (0.09, 0.07, 0.03),
              mass: float = 0.2) -> _ObjectSpec:
  """An open-top box: a floor slab and four walls (5 boxes)."""
  hx, hy, hz = half
  t = 0.005  # half thickness of floor and walls
  geoms = [_Geom(_BOX, (hx, hy, t), (0.0, 0.0, -hz + t), material="box")]
  wall_hz = hz - t
  for s in (1, -1):
    geoms.append(_Geom(_BOX, (t, hy, wall_hz), (s * (hx - t), 0.0, t), role="upper", material="box"))
    geoms.append(_Geom(_BOX, (hx - 2 * t, t, wall_hz), (0.0, s * (hy - t), t), role="upper", material="box"))
  floor_top = -hz + 2 * t
  info = ObjectInfo(name, "box", None, half, floor_top, (hx - 2 * t, hy - 2 * t), hz, mass)
  return _ObjectSpec(info, tuple(geoms))


# ---- per-family layout ------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class _Layout:
  """World-frame furniture and default placements of one task family."""

  table_center: tuple[float, float]
  table_half: tuple[float, float]
  objects: tuple[_ObjectSpec, ...]
  default_xy_yaw: tuple[tuple[float, float, float], ...]  # qpos0 placement of each object
  regions: tuple[tuple[str, tuple[float, float], tuple[float, float]], ...]  # name, lo, hi (world xy)
  visual_regions: tuple[str, ...]  # regions drawn on the table
  front_eye: tuple[float, float, float]
  front_target: tuple[float, float, float]


_H = TABLE_TOP_Z
# Humanoid objects sized for GR1's hand (thumb opens ~5.8 cm off the palm, closes round ~3.5-4.5 cm).
_HU_CARTON_HALF = (0.02, 0.02, 0.05)
_HU_BREAD_HALF = (0.055, 0.02, 0.045)
_LAYOUTS = {
    "single_arm": _Layout(
        table_center=(0.0, 0.0), table_half=(0.65, 0.7),
        objects=(_cube("cube_red", "red"), _cube("cube_green", "green"), _plate("plate_blue", "blue"),
                 _plate("plate_yellow", "yellow"), _bread()),
        default_xy_yaw=((0.0, 0.12, 0.0), (0.12, -0.05, 0.0), (0.12, 0.1, 0.0), (-0.05, -0.1, 0.0),
                        (-0.05, 0.05, 0.0)),
        # Reached by the panda top-down (base at x = -0.45): x 0.35-0.65 m in front of it.
        regions=(("workspace", (-0.10, -0.18), (0.20, 0.18)),
                 ("centre", (-0.05, -0.08), (0.15, 0.08)),
                 ("target_left", (-0.08, 0.23), (0.18, 0.35)),
                 ("target_right", (-0.08, -0.35), (0.18, -0.23))),
        visual_regions=("target_left", "target_right"),
        front_eye=(0.85, 0.0, _H + 0.55), front_target=(-0.05, 0.0, _H + 0.08)),
    "bimanual": _Layout(
        table_center=(0.0, 0.05), table_half=(0.62, 0.38),
        objects=(_cube("cube_red", "red"), _cube("cube_blue", "blue"), _plate("plate_left", "white"),
                 _plate("plate_right", "white"), _tray(), _open_box()),
        default_xy_yaw=((-0.24, 0.18, 0.0), (0.24, 0.18, 0.0), (-0.28, 0.0, 0.0), (0.28, 0.0, 0.0),
                        (0.0, -0.08, 0.0), (0.0, 0.16, 0.0)),
        # Reached top-down by the arm on that side (aloha and arx); the centre by both.
        regions=(("left", (-0.30, -0.14), (-0.19, 0.22)),
                 ("right", (0.19, -0.14), (0.30, 0.22)),
                 ("left_plate", (-0.32, -0.06), (-0.25, 0.16)),
                 ("right_plate", (0.25, -0.06), (0.32, 0.16)),
                 ("centre_front", (-0.03, -0.10), (0.03, -0.06)),
                 ("centre_back", (-0.03, 0.14), (0.03, 0.18))),
        visual_regions=(),
        front_eye=(0.0, -0.95, _H + 0.65), front_target=(0.0, 0.08, _H + 0.05)),
    "humanoid": _Layout(
        table_center=(0.1, 0.0), table_half=(0.3, 0.6),
        objects=(_bread(mass=0.15, half=_HU_BREAD_HALF), _carton(half=_HU_CARTON_HALF), _tray(half_xy=(0.1, 0.07)),
                 _plate("plate", "white"), _open_box()),
        default_xy_yaw=((0.0, 0.12, np.pi / 2), (0.0, -0.12, 0.0), (0.145, 0.0, np.pi / 2),
                        (0.14, 0.245, 0.0), (0.14, -0.245, np.pi / 2)),
        # Reached by the hands at the home waist pitch (see _HOME); the head camera sees from
        # about 0.35 m in front of the pelvis (x = 0): a front row for loose objects, the tray
        # behind it in the middle, plate and box on the sides.
        regions=(("front", (-0.01, -0.2), (0.01, 0.2)),
                 ("front_left", (-0.01, 0.06), (0.01, 0.2)),
                 ("front_right", (-0.01, -0.2), (0.01, -0.06)),
                 ("centre", (0.14, -0.01), (0.15, 0.01)),
                 ("left", (0.13, 0.235), (0.15, 0.255)),
                 ("right", (0.13, -0.255), (0.15, -0.235))),
        visual_regions=(),
        front_eye=(0.95, 0.0, _H + 0.6), front_target=(-0.15, 0.0, _H + 0.12)),
}
_LAYOUTS["human_hand"] = _LAYOUTS["single_arm"]

# Where the robot's base site goes (world xyz, yaw) and its home joint values.
_ROBOT_POSE = {
    "panda": ((-0.45, 0.0, _H), 0.0),
    "aloha": ((0.0, 0.0, _H), 0.0),
    "arx": ((0.0, 0.0, _H), 0.0),
    "gr1": ((-0.35, 0.0, _H), 0.0),
    "human_hand": ((-0.3, -0.05, _H + 0.2), 0.0),
}
# GR1 home: torso pitched 0.35 rad forward (the head camera then sees the workspace), hands
# above the table's far half. Left arm values; the right arm mirrors them (axis signs differ).
_GR1_HOME_ARM = (0.4, -0.25, 0.0, 1.5, 0.0, 0.0, 0.0)  # shoulder p/r/y, elbow, wrist y/r/p
_GR1_MIRROR = (-1, -1, -1, -1, -1, 1, 1)
_HOME = {
    "panda": {**{f"joint{i + 1}": v for i, v in enumerate((0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785))},
              "finger_joint1": 0.04, "finger_joint2": 0.04},
    "aloha": {f"{s}_{j}": v for s in ("left", "right") for j, v in zip(
        ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate", "finger", "finger_mimic"),
        (0.0, -0.96, 1.16, 0.0, -0.3, 0.0, 0.037, 0.037))},
    "arx": {f"{s}_{j}": v for s in ("left", "right") for j, v in zip(
        ("base_yaw", "shoulder_pitch", "elbow_pitch", "wrist_pitch", "wrist_yaw", "wrist_roll", "finger",
         "finger_mimic"), (0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.044, 0.044))},
    "gr1": {**{f"left_{j}": v for j, v in zip(
        ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow_pitch", "wrist_yaw", "wrist_roll",
         "wrist_pitch"), _GR1_HOME_ARM)},
            **{f"right_{j}": s * v for j, v, s in zip(
                ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow_pitch", "wrist_yaw", "wrist_roll",
                 "wrist_pitch"), _GR1_HOME_ARM, _GR1_MIRROR)},
            "waist_pitch": 0.35, "left_thumb_yaw": 1.2, "right_thumb_yaw": 1.2},
    "human_hand": {},
}
#: The K views of each scene, in slot order (slot 0: the main view).
_VIEWS = {"panda": ("front", "robot/wrist_cam"),
          "aloha": ("front", "robot/left_wrist_cam", "robot/right_wrist_cam"),
          "arx": ("front", "robot/left_wrist_cam", "robot/right_wrist_cam"),
          "gr1": ("front", "robot/head_cam"),
          "human_hand": ("ego", "front")}
_EGO_EYE = (-0.62, -0.05, _H + 0.5)
_EGO_TARGET = (0.03, 0.0, _H)

# ---- small geometry helpers (host side) ------------------------------------------------------


def yaw_quat(yaw_rad: float) -> np.ndarray:
  """``(4,)`` wxyz quaternion of a rotation about world z."""
  return np.array([np.cos(0.5 * yaw_rad), 0.0, 0.0, np.sin(0.5 * yaw_rad)])


def look_at_quat(eye: Sequence[float], target: Sequence[float], up: Sequence[float] = (0, 0, 1)) -> np.ndarray:
  """wxyz quaternion of a MuJoCo camera frame (-z forward, +y up) at ``eye`` looking at ``target``."""
  fwd = np.asarray(target, float) - np.asarray(eye, float)
  fwd /= np.linalg.norm(fwd)
  x = np.cross(fwd, np.asarray(up, float))
  if np.linalg.norm(x) < 1e-9:  # looking straight along `up`
    x = np.cross(fwd, np.array([1.0, 0.0, 0.0]))
  x /= np.linalg.norm(x)
  y = np.cross(x, fwd)
  R = np.stack([x, y, -fwd], axis=1)
  q = np.zeros(4)
  mujoco.mju_mat2Quat(q, R.reshape(-1))
  return q


# ---- the Scene ----------------------------------------------------------------------------


@_pytree.dataclass
class SceneStatic:
  """The arrays of a scene that task code reads, as a pytree (jit/vmap friendly).

  Shapes: O objects, R regions, M manipulators, S grasp sites.

  Attributes:
    table_top_z: ``()`` m.
    table_lo, table_hi: ``(2,)`` xy extent of the table top (world, m).
    region_lo, region_hi: ``(R, 2)`` named xy boxes (world, m).
    obj_half: ``(O, 3)`` bounding-box half sizes (m).
    obj_support_z, obj_wall_top_z: ``(O,)`` see :class:`ObjectInfo` (m).
    obj_inner_half: ``(O, 2)`` m.
    obj_handles: ``(O, 2, 3)`` body-frame handle points (zeros where none) (m).
    grasp_chain: kinematics chain of the grasp sites (FK from ``qpos``).
    grasp_weight: ``(M, S)`` grasp point of manipulator m = sum_s w[m, s] site_s.
    object_names, region_names: static.
    object_qpos_adr: static ``qpos`` address of each object's freejoint.
    object_dof_adr: static ``qvel`` address of each object's freejoint.
    embodiment: static name.
  """

  table_top_z: jax.Array
  table_lo: jax.Array
  table_hi: jax.Array
  region_lo: jax.Array
  region_hi: jax.Array
  obj_half: jax.Array
  obj_support_z: jax.Array
  obj_wall_top_z: jax.Array
  obj_inner_half: jax.Array
  obj_handles: jax.Array
  grasp_chain: kinematics.Chain
  grasp_weight: jax.Array
  object_names: tuple = _pytree.static_field(default=())
  region_names: tuple = _pytree.static_field(default=())
  object_qpos_adr: tuple = _pytree.static_field(default=())
  object_dof_adr: tuple = _pytree.static_field(default=())
  embodiment: str = _pytree.static_field(default="")

  def object_index(self, name: str) -> int:
    try:
      return self.object_names.index(name)
    except ValueError:
      raise KeyError(f"object {name!r} is not in scene {self.embodiment!r}; objects: "
                     f"{list(self.object_names)}") from None

  def region_index(self, name: str) -> int:
    try:
      return self.region_names.index(name)
    except ValueError:
      raise KeyError(f"region {name!r} is not in scene {self.embodiment!r}; regions: "
                     f"{list(self.region_names)}") from None

  def object_poses(self, qpos: jax.Array) -> jax.Array:
    """``(O, 7)`` free-joint qpos (xyz, quat wxyz) of every object from a model ``qpos (nq,)``."""
    qpos = jnp.asarray(qpos)
    return jnp.stack([qpos[a:a + 7] for a in self.object_qpos_adr])

  def object_speeds(self, qvel: jax.Array) -> jax.Array:
    """``(O,)`` linear speed of every object (m/s) from a model ``qvel (nv,)``."""
    qvel = jnp.asarray(qvel)
    v = jnp.stack([qvel[a:a + 3] for a in self.object_dof_adr])
    return jnp.sqrt(jnp.sum(v * v, axis=-1) + 1e-12)  # eps: finite gradient at rest

  def grasp_points(self, qpos: jax.Array) -> jax.Array:
    """``(M, 3)`` world grasp point of each manipulator (p1, or thumb-index midpoint) by FK."""
    q = jnp.asarray(qpos)[self.grasp_chain.qpos_adr]
    pos, _ = kinematics.fk(self.grasp_chain, q)
    return self.grasp_weight @ pos


@dataclasses.dataclass(frozen=True, eq=False)
class Scene:
  """A composed tabletop scene (compiled model plus the names task code needs).

  Attributes:
    name: ``"<embodiment>_table"``.
    embodiment: registry name of the robot.
    family: the embodiment's family.
    model: compiled ``mujoco.MjModel`` (loaded from ``xml_path``).
    xml_path: the scene MJCF.
    robot_prefix: prefix of every robot element name inside the scene.
    objects: free-object body names, in ``SceneStatic`` / ``TaskParams`` order.
    object_info: one :class:`ObjectInfo` per object.
    cameras: the K views in order (slot 0 is the main view).
    moving_camera_body: mocap body carrying the egocentric camera, else None.
    table_top_z: m.
    regions: ``{name: ((x_lo, y_lo), (x_hi, y_hi))}`` world-frame xy boxes.
    grasp_sites: per manipulator (left first), the sites whose mean is its
      grasp point.
    home_qpos: ``(nq,)`` keyframe "home": robot home pose, objects at their
      default placement.
    home_ctrl: ``(nu,)`` actuator targets that hold the home pose.
  """

  name: str
  embodiment: str
  family: str
  model: mujoco.MjModel
  xml_path: pathlib.Path
  robot_prefix: str
  objects: tuple[str, ...]
  object_info: tuple[ObjectInfo, ...]
  cameras: tuple[str, ...]
  moving_camera_body: str | None
  table_top_z: float
  table_xy: tuple[tuple[float, float], tuple[float, float]]
  regions: dict
  grasp_sites: tuple[tuple[str, ...], ...]
  home_qpos: np.ndarray
  home_ctrl: np.ndarray

  # ---- timing --------------------------------------------------------------------------
  @property
  def timestep(self) -> float:
    return float(self.model.opt.timestep)

  @property
  def n_substeps(self) -> int:
    return N_SUBSTEPS

  @property
  def control_dt(self) -> float:
    return self.timestep * N_SUBSTEPS

  # ---- names -> indices -----------------------------------------------------------------
  def object_index(self, name: str) -> int:
    try:
      return self.objects.index(name)
    except ValueError:
      raise KeyError(f"object {name!r} is not in scene {self.name!r}; objects: {list(self.objects)}") from None

  def object_joint_id(self, name: str) -> int:
    self.object_index(name)
    return mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, name)

  def object_qpos_adr(self, name: str) -> int:
    """Address in ``qpos`` of the object's freejoint (xyz then quat wxyz)."""
    return int(self.model.jnt_qposadr[self.object_joint_id(name)])

  def object_dof_adr(self, name: str) -> int:
    """Address in ``qvel`` of the object's freejoint (linear then angular velocity)."""
    return int(self.model.jnt_dofadr[self.object_joint_id(name)])

  def object_body_id(self, name: str) -> int:
    self.object_index(name)
    return mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)

  def camera_id(self, name: str) -> int:
    i = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, name)
    if i < 0:
      have = [mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_CAMERA, c) for c in range(self.model.ncam)]
      raise KeyError(f"camera {name!r} is not in scene {self.name!r}; cameras: {have}")
    return i

  @property
  def camera_ids(self) -> tuple[int, ...]:
    """Model camera ids of :attr:`cameras`, in order."""
    return tuple(self.camera_id(c) for c in self.cameras)

  @property
  def mocap_id(self) -> int | None:
    """Row of ``data.mocap_pos`` that carries the moving camera, else None."""
    if self.moving_camera_body is None:
      return None
    return int(self.model.body_mocapid[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY,
                                                         self.moving_camera_body)])

  def robot_joint_qpos_adr(self, joint: str) -> int:
    """qpos address of a robot joint given by its name in the robot MJCF (no prefix)."""
    j = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, self.robot_prefix + joint)
    if j < 0:
      raise KeyError(f"robot joint {joint!r} is not in scene {self.name!r}")
    return int(self.model.jnt_qposadr[j])

  def robot_geometry(self):
    """:func:`ucag_jax.anchors.robot_geometry` of the robot inside this scene."""
    from ucag_jax import anchors
    return anchors.robot_geometry(self.embodiment, self.model, prefix=self.robot_prefix)

  # ---- state -----------------------------------------------------------------------------
  def make_data(self, object_qpos: np.ndarray | None = None) -> mujoco.MjData:
    """C ``MjData`` at the home keyframe, objects optionally placed (``(O, 7)``), after ``mj_forward``."""
    d = mujoco.MjData(self.model)
    d.qpos[:] = self.home_qpos
    d.ctrl[:] = self.home_ctrl
    if object_qpos is not None:
      d.qpos[:] = self.with_objects(self.home_qpos, object_qpos)
    mujoco.mj_forward(self.model, d)
    return d

  def with_objects(self, qpos: np.ndarray, object_qpos: np.ndarray) -> np.ndarray:
    """``qpos (nq,)`` with every object's free joint set from ``object_qpos (O, 7)``."""
    out = np.array(qpos, np.float64, copy=True)
    object_qpos = np.asarray(object_qpos, np.float64)
    for i, name in enumerate(self.objects):
      a = self.object_qpos_adr(name)
      out[a:a + 7] = object_qpos[i]
    return out

  @functools.cached_property
  def static(self) -> SceneStatic:
    """The :class:`SceneStatic` pytree of this scene (cached)."""
    m = self.model
    sites = tuple(s for group in self.grasp_sites for s in group)
    chain = kinematics.chain_from_model(m, sites)
    weight = np.zeros((len(self.grasp_sites), len(sites)))
    k = 0
    for i, group in enumerate(self.grasp_sites):
      weight[i, k:k + len(group)] = 1.0 / len(group)
      k += len(group)
    names = tuple(self.regions)
    info = self.object_info
    return SceneStatic(
        table_top_z=np.asarray(self.table_top_z), table_lo=np.asarray(self.table_xy[0]),
        table_hi=np.asarray(self.table_xy[1]),
        region_lo=np.array([self.regions[n][0] for n in names]).reshape(-1, 2),
        region_hi=np.array([self.regions[n][1] for n in names]).reshape(-1, 2),
        obj_half=np.array([o.half_extents for o in info]),
        obj_support_z=np.array([o.support_z for o in info]),
        obj_wall_top_z=np.array([o.wall_top_z for o in info]),
        obj_inner_half=np.array([o.inner_half for o in info]),
        obj_handles=np.array([(list(o.handles) + [(0.0, 0.0, 0.0)] * 2)[:2] for o in info]),
        grasp_chain=chain, grasp_weight=weight, object_names=self.objects, region_names=names,
        object_qpos_adr=tuple(self.object_qpos_adr(n) for n in self.objects),
        object_dof_adr=tuple(self.object_dof_adr(n) for n in self.objects), embodiment=self.embodiment)


# ---- composition ---------------------------------------------------------------------------------


def _add_materials(spec: mujoco.MjSpec) -> None:
  for name, rgba in _MATERIALS.items():
    spec.add_material(name=name, rgba=list(rgba))


def _add_geom(body, g: _Geom, name: str, mass: float | None = None):
  contype, conaffinity = {"solid": _SOLID, "upper": _UPPER, "visual": _VISUAL}[g.role]
  size = list(g.size) + [0.0] * (3 - len(g.size))
  kw = dict(name=name, type=g.type, size=size, pos=list(g.pos), quat=list(g.quat), contype=contype,
            conaffinity=conaffinity, condim=_OBJ_CONDIM, friction=list(_OBJ_FRICTION), material=g.material)
  if g.role == "visual":
    kw["density"] = 0.0
  elif mass is not None:
    kw["mass"] = mass
  return body.add_geom(**kw)


def _add_object(spec: mujoco.MjSpec, obj: _ObjectSpec, xy_yaw: tuple[float, float, float]) -> None:
  info = obj.info
  x, y, yaw = xy_yaw
  body = spec.worldbody.add_body(name=info.name, pos=[x, y, TABLE_TOP_Z + info.rest_z], quat=list(yaw_quat(yaw)))
  body.add_freejoint(name=info.name)
  colliding = [g for g in obj.geoms if g.role != "visual"]
  vols = np.array([8.0 * np.prod(g.size) if g.type == _BOX else np.pi * g.size[0] ** 2 * (2 * g.size[1] + 4 / 3 * g.size[0])
                   for g in colliding])
  masses = info.mass * vols / vols.sum()
  k = 0
  for i, g in enumerate(obj.geoms):
    if g.role == "visual":
      _add_geom(body, g, f"{info.name}_vis{i}")
    else:
      _add_geom(body, g, f"{info.name}_geom{i}", mass=float(masses[k]))
      k += 1


def _add_table(spec: mujoco.MjSpec, lay: _Layout) -> None:
  (cx, cy), (hx, hy) = lay.table_center, lay.table_half
  wb = spec.worldbody
  wb.add_geom(name="floor", type=_PLANE, size=[3.0, 3.0, 0.05], contype=_FLOOR[0], conaffinity=_FLOOR[1],
              condim=3, material="floor")
  wb.add_geom(name="table_top", type=_BOX, size=[hx, hy, 0.02], pos=[cx, cy, TABLE_TOP_Z - 0.02],
              contype=_TABLE[0], conaffinity=_TABLE[1], condim=3, friction=[1.0, 0.005, 0.0001], material="table")
  leg_h = 0.5 * (TABLE_TOP_Z - 0.04)
  for sx in (1, -1):
    for sy in (1, -1):
      wb.add_geom(name=f"table_leg_{'p' if sx > 0 else 'n'}{'p' if sy > 0 else 'n'}", type=_BOX,
                  size=[0.025, 0.025, leg_h], pos=[cx + sx * (hx - 0.05), cy + sy * (hy - 0.05), leg_h],
                  contype=0, conaffinity=0, material="table_leg")
  for name, lo, hi in lay.regions:
    if name in lay.visual_regions:
      c = 0.5 * (np.asarray(lo) + np.asarray(hi))
      h = 0.5 * (np.asarray(hi) - np.asarray(lo))
      wb.add_geom(name=f"region_{name}", type=_BOX, size=[h[0], h[1], 0.0005],
                  pos=[c[0], c[1], TABLE_TOP_Z + 0.0005], contype=0, conaffinity=0, material="region")


def _compose(embodiment: str) -> tuple[mujoco.MjSpec, dict]:
  emb = embodiments.get(embodiment)
  family = emb.family
  lay = _LAYOUTS[family]
  spec = mujoco.MjSpec()
  spec.modelname = f"{embodiment}_table"
  spec.compiler.degree = False
  spec.compiler.autolimits = True
  opt = spec.option
  opt.timestep = TIMESTEP
  opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
  opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
  opt.iterations = 10
  opt.ls_iterations = 8
  opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
  opt.impratio = 5.0
  spec.stat.center = [lay.table_center[0], lay.table_center[1], TABLE_TOP_Z]
  spec.stat.extent = 1.5
  spec.visual.global_.offwidth = 640
  spec.visual.global_.offheight = 480
  spec.add_numeric(name="max_geom_pairs", data=[float(MAX_GEOM_PAIRS)])
  spec.add_numeric(name="max_contact_points", data=[float(MAX_CONTACT_POINTS)])
  _add_materials(spec)

  spec.worldbody.add_light(name="sun", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, dir=[0.3, 0.2, -1.0],
                           pos=[0, 0, 3], diffuse=[0.7, 0.7, 0.7], specular=[0.2, 0.2, 0.2], castshadow=True)
  spec.worldbody.add_light(name="fill", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, dir=[-0.4, -0.3, -0.6],
                           pos=[0, 0, 3], diffuse=[0.3, 0.3, 0.3], specular=[0, 0, 0], castshadow=False)
  _add_table(spec, lay)

  # The robot: its base site lands on the attachment frame.
  robot = mujoco.MjSpec.from_file(str(emb.mjcf_path))
  (px, py, pz), yaw = _ROBOT_POSE[embodiment]
  frame = spec.worldbody.add_frame(pos=[px, py, pz], quat=list(yaw_quat(yaw)))
  spec.attach(robot, prefix=ROBOT_PREFIX, frame=frame)

  for obj, xy_yaw in zip(lay.objects, lay.default_xy_yaw):
    _add_object(spec, obj, xy_yaw)
  containers = [o.info.name for o in lay.objects if o.info.kind in _CONTAINERS]
  for i, a in enumerate(containers):
    for b in containers[i + 1:]:
      spec.add_exclude(bodyname1=a, bodyname2=b)

  front_quat = look_at_quat(lay.front_eye, lay.front_target)
  spec.worldbody.add_camera(name="front", pos=list(lay.front_eye), quat=list(front_quat), fovy=FRONT_FOVY_DEG)
  moving = None
  if family == "human_hand":
    moving = "ego_mount"
    mount = spec.worldbody.add_body(name=moving, mocap=True, pos=list(_EGO_EYE),
                                    quat=list(look_at_quat(_EGO_EYE, _EGO_TARGET)))
    mount.add_camera(name="ego", fovy=EGO_FOVY_DEG)
  cams = _VIEWS[embodiment]
  meta = dict(family=family, layout=lay, cameras=cams, moving=moving)
  return spec, meta


def _home(spec: mujoco.MjSpec, embodiment: str) -> tuple[np.ndarray, np.ndarray]:
  """Home keyframe: robot joints from ``_HOME`` (others at qpos0), actuators holding them."""
  m = spec.compile()
  qpos = m.qpos0.copy()
  for j, v in _HOME[embodiment].items():
    jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, ROBOT_PREFIX + j)
    if jid < 0:
      raise KeyError(f"home joint {j!r} not in {embodiment}")
    qpos[m.jnt_qposadr[jid]] = v
  ctrl = np.zeros(m.nu)
  for a in range(m.nu):
    if m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT:
      raise ValueError(f"{embodiment}: actuator {a} is not a joint actuator")
    jid = m.actuator_trnid[a, 0]
    ctrl[a] = np.clip(qpos[m.jnt_qposadr[jid]], *m.actuator_ctrlrange[a])
  return qpos, ctrl


_HEADER = """<!--
  {name}: generated by ucag_jax.sim.scenes.build_all() from assets/robots/{robot}.xml;
  do not edit by hand (edit ucag_jax/sim/scenes.py and regenerate).

  World: z up, floor at z = 0, table top at z = {table:.2f} m. The robot's elements carry the
  prefix "{prefix}". Free objects: {objects}.
  Cameras (views in order): {cameras}; fixed "front" camera fovy {fovy:g} deg
  (K = [[f, 0, S/2], [0, f, S/2], [0, 0, 1]], f = 0.5 S / tan(fovy/2) for S x S images).
  Physics: timestep {dt:g} s, implicitfast, Newton 10 iterations / 8 line-search iterations,
  pyramidal cones, impratio 5; control at {hz:g} Hz = {n} substeps. Finger pads condim 4
  friction 1.5, objects condim 3 friction 1.0: grasps are friction contacts only.
  Collision classes: pads (2, 1), table (1, 0), floor (8, 0), object solid (5, 13), object
  upper walls (5, 4), visual (0, 0); container objects exclude each other.
-->
"""


def _scene_path(embodiment: str, out_dir: pathlib.Path) -> pathlib.Path:
  return pathlib.Path(out_dir) / f"{embodiment}_table.xml"


def build_xml(embodiment: str) -> str:
  """The scene MJCF text of one embodiment (what :func:`build_all` writes)."""
  spec, meta = _compose(embodiment)
  qpos, ctrl = _home(spec, embodiment)
  key = spec.add_key(name="home", qpos=list(qpos), ctrl=list(ctrl))
  if meta["moving"] is not None:
    key.mpos = list(_EGO_EYE)
    key.mquat = list(look_at_quat(_EGO_EYE, _EGO_TARGET))
  spec.compile()
  header = _HEADER.format(name=f"{embodiment}_table", robot=embodiment, table=TABLE_TOP_Z, prefix=ROBOT_PREFIX,
                          objects=", ".join(o.info.name for o in meta["layout"].objects),
                          cameras=", ".join(meta["cameras"]), fovy=FRONT_FOVY_DEG, dt=TIMESTEP, hz=CONTROL_HZ,
                          n=N_SUBSTEPS)
  return header + spec.to_xml()


def build_all(out_dir: str | pathlib.Path = SCENES_DIR,
              names: Iterable[str] | None = None) -> list[pathlib.Path]:
  """Regenerate ``<out_dir>/<embodiment>_table.xml`` for the built-in embodiments; returns the paths."""
  out_dir = pathlib.Path(out_dir)
  out_dir.mkdir(parents=True, exist_ok=True)
  paths = []
  for name in (names or SCENE_EMBODIMENTS):
    path = _scene_path(name, out_dir)
    path.write_text(build_xml(name))
    paths.append(path)
  if out_dir.resolve() == SCENES_DIR.resolve():
    get_scene.cache_clear()
  return paths


#: Embodiments that have a built-in scene.
SCENE_EMBODIMENTS = ("aloha", "arx", "gr1", "human_hand", "panda")


def _grasp_sites(emb) -> tuple[tuple[str, ...], ...]:
  if emb.family == "human_hand":
    # MediaPipe kp04 (thumb tip) and kp08 (index tip): the human p1 (anchors.human_anchors).
    return ((ROBOT_PREFIX + emb.keypoint_sites[4], ROBOT_PREFIX + emb.keypoint_sites[8]),)
  return tuple((ROBOT_PREFIX + m.p1_site,) for m in emb.manipulators)


@functools.lru_cache(maxsize=None)
def get_scene(embodiment: str) -> Scene:
  """The tabletop :class:`Scene` of a built-in embodiment, loaded from ``assets/scenes`` (cached).

  Raises:
    KeyError: for a name without a scene, listing the known ones.
  """
  if embodiment not in SCENE_EMBODIMENTS:
    raise KeyError(f"no scene for embodiment {embodiment!r}; scenes exist for: {', '.join(SCENE_EMBODIMENTS)}")
  path = _scene_path(embodiment, SCENES_DIR)
  if not path.is_file():
    raise FileNotFoundError(f"{path} is missing; run ucag_jax.sim.scenes.build_all() to generate it")
  model = mujoco.MjModel.from_xml_path(str(path))
  emb = embodiments.get(embodiment)
  lay = _LAYOUTS[emb.family]
  key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
  cams = _VIEWS[embodiment]
  (cx, cy), (hx, hy) = lay.table_center, lay.table_half
  return Scene(
      name=f"{embodiment}_table", embodiment=embodiment, family=emb.family, model=model, xml_path=path,
      robot_prefix=ROBOT_PREFIX, objects=tuple(o.info.name for o in lay.objects),
      object_info=tuple(o.info for o in lay.objects), cameras=cams,
      moving_camera_body="ego_mount" if emb.family == "human_hand" else None, table_top_z=TABLE_TOP_Z,
      table_xy=((cx - hx, cy - hy), (cx + hx, cy + hy)),
      regions={n: (tuple(lo), tuple(hi)) for n, lo, hi in lay.regions}, grasp_sites=_grasp_sites(emb),
      home_qpos=model.key_qpos[key].copy(), home_ctrl=model.key_ctrl[key].copy())
