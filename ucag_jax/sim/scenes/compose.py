"""Scene composition: the table of the robot's task family, the robot at its base pose, the cameras.

:func:`compose` builds the ``mujoco.MjSpec`` of a registered embodiment's scene
from its :class:`~ucag_jax.embodiments.SceneSpec` (base pose, home pose,
views) and its family's :class:`~.layouts.TableLayout`; :func:`build_xml`
writes it as MJCF (what ``assets/scenes/`` holds for the built-ins) and
:func:`compile_model` compiles it in memory (a robot registered at run time).
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Sequence

import mujoco
import numpy as np

from ucag_jax import embodiments
from ucag_jax.sim.scenes import layouts
from ucag_jax.sim.scenes import objects

SCENES_DIR = pathlib.Path(__file__).resolve().parents[3] / "assets" / "scenes"
ROBOT_PREFIX = "robot/"

TIMESTEP = 0.005  # s
N_SUBSTEPS = 10
CONTROL_HZ = 20.0
CONTROL_DT = TIMESTEP * N_SUBSTEPS  # 0.05 s
FRONT_FOVY_DEG = 45.0
EGO_FOVY_DEG = 70.0


@dataclasses.dataclass(frozen=True)
class ContactSettings:
  """Solver iterations and the contacts a scene computes (C MuJoCo and MJX read the same model).

  Attributes:
    iterations: Newton iterations per physics step (MJX runs up to this many
      under ``vmap`` until every environment has converged).
    ls_iterations: line-search iterations per Newton iteration (under ``vmap``
      the line search's ``cond`` becomes a select: MJX always runs all of them).
    pad_condim: contact dimension of the robots' pad geoms (collision class
      (2, 1)); 3 = sliding friction, 4 adds torsional friction; None: what
      the robot MJCF says (its pad class).
    floor_collides: whether objects collide with the floor plane.
    max_contact_points: MJX: contacts kept per condim group (deepest first);
      C MuJoCo ignores it.
    max_geom_pairs: MJX: geom pairs kept per collision function (nearest
      first, a broad phase); C MuJoCo ignores it.
  """

  iterations: int
  ls_iterations: int
  pad_condim: int | None
  floor_collides: bool
  max_contact_points: int
  max_geom_pairs: int


#: The scenes' settings (issue 19, item 3: experiments/results/bench_contacts_cpu.md has the numbers).
CONTACTS = ContactSettings(
    iterations=8,  # 4-6 broke the C panda push (5: 84 %, 6: 95 %, 8 and 10: 98 % of seeds 0-99)
    ls_iterations=4,  # MJX under vmap runs all of them; 4 pushes as well as 8 (98 %)
    pad_condim=None,  # the robot MJCF's: 3 (panda, aloha, arx, human_hand: one condim group), gr1 4
    floor_collides=False,  # an object off the table has failed its task already; it falls through
    max_contact_points=48,  # MJX, deepest first: expert episodes touch at most 40 at once (none dropped)
    max_geom_pairs=48,  # MJX, nearest first: 24 dropped up to 16 active contacts in aloha cubes_in_box
)
#: The settings before issue 19 (kept to compare against: ``experiments/bench_sim.py --compare-contacts``).
LEGACY_CONTACTS = ContactSettings(iterations=10, ls_iterations=8, pad_condim=4, floor_collides=True,
                                  max_contact_points=64, max_geom_pairs=24)
MAX_GEOM_PAIRS = CONTACTS.max_geom_pairs
MAX_CONTACT_POINTS = CONTACTS.max_contact_points
#: The mocap body carrying the human hand's egocentric camera "ego".
EGO_MOUNT = "ego_mount"

# Collision classes (see the ``ucag_jax.sim.scenes`` docstring).
_TABLE = (1, 0)
_FLOOR = (8, 0)  # with ContactSettings.floor_collides; else (0, 0)
_PAD = (2, 1)  # the robot MJCFs' pad class
_SOLID = (5, 13)
_UPPER = (5, 4)
_VISUAL = (0, 0)
_OBJ_FRICTION = (1.0, 0.005, 0.0001)
_OBJ_CONDIM = 3

#: Embodiments whose scene is shipped in ``assets/scenes`` (:func:`build_all` writes them).
SCENE_EMBODIMENTS = ("aloha", "arx", "gr1", "human_hand", "panda")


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



# ---- composition ---------------------------------------------------------------------------------


def _add_materials(spec: mujoco.MjSpec) -> None:
  for name, rgba in objects.MATERIALS.items():
    spec.add_material(name=name, rgba=list(rgba))


def _add_geom(body, g: objects.Geom, name: str, mass: float | None = None):
  contype, conaffinity = {"solid": _SOLID, "upper": _UPPER, "visual": _VISUAL}[g.role]
  size = list(g.size) + [0.0] * (3 - len(g.size))
  kw = dict(name=name, type=g.type, size=size, pos=list(g.pos), quat=list(g.quat), contype=contype,
            conaffinity=conaffinity, condim=_OBJ_CONDIM, friction=list(_OBJ_FRICTION), material=g.material)
  if g.role == "visual":
    kw["density"] = 0.0
  elif mass is not None:
    kw["mass"] = mass
  return body.add_geom(**kw)


def _add_object(spec: mujoco.MjSpec, obj: objects.ObjectSpec, xy_yaw: tuple[float, float, float]) -> None:
  info = obj.info
  x, y, yaw = xy_yaw
  body = spec.worldbody.add_body(name=info.name, pos=[x, y, layouts.TABLE_TOP_Z + info.rest_z], quat=list(yaw_quat(yaw)))
  body.add_freejoint(name=info.name)
  colliding = [g for g in obj.geoms if g.role != "visual"]
  vols = np.array([8.0 * np.prod(g.size) if g.type == objects.BOX else np.pi * g.size[0] ** 2 * (2 * g.size[1] + 4 / 3 * g.size[0])
                   for g in colliding])
  masses = info.mass * vols / vols.sum()
  k = 0
  for i, g in enumerate(obj.geoms):
    if g.role == "visual":
      _add_geom(body, g, f"{info.name}_vis{i}")
    else:
      _add_geom(body, g, f"{info.name}_geom{i}", mass=float(masses[k]))
      k += 1


def _add_table(spec: mujoco.MjSpec, lay: layouts.TableLayout, contacts: ContactSettings) -> None:
  (cx, cy), (hx, hy) = lay.table_center, lay.table_half
  wb = spec.worldbody
  floor = _FLOOR if contacts.floor_collides else _VISUAL
  wb.add_geom(name="floor", type=objects.PLANE, size=[3.0, 3.0, 0.05], contype=floor[0], conaffinity=floor[1],
              condim=3, material="floor")
  wb.add_geom(name="table_top", type=objects.BOX, size=[hx, hy, 0.02], pos=[cx, cy, layouts.TABLE_TOP_Z - 0.02],
              contype=_TABLE[0], conaffinity=_TABLE[1], condim=3, friction=[1.0, 0.005, 0.0001], material="table")
  leg_h = 0.5 * (layouts.TABLE_TOP_Z - 0.04)
  for sx in (1, -1):
    for sy in (1, -1):
      wb.add_geom(name=f"table_leg_{'p' if sx > 0 else 'n'}{'p' if sy > 0 else 'n'}", type=objects.BOX,
                  size=[0.025, 0.025, leg_h], pos=[cx + sx * (hx - 0.05), cy + sy * (hy - 0.05), leg_h],
                  contype=0, conaffinity=0, material="table_leg")
  for name, lo, hi in lay.regions:
    if name in lay.visual_regions:
      c = 0.5 * (np.asarray(lo) + np.asarray(hi))
      h = 0.5 * (np.asarray(hi) - np.asarray(lo))
      wb.add_geom(name=f"region_{name}", type=objects.BOX, size=[h[0], h[1], 0.0005],
                  pos=[c[0], c[1], layouts.TABLE_TOP_Z + 0.0005], contype=0, conaffinity=0, material="region")


def scene_spec(emb: embodiments.Embodiment) -> embodiments.SceneSpec:
  """The embodiment's :class:`~ucag_jax.embodiments.SceneSpec`; raises ``KeyError`` if it has none."""
  if emb.scene is None:
    raise KeyError(f"embodiment {emb.name!r} has no scene: register it with scene=embodiments.SceneSpec(...); "
                   f"embodiments with a scene: {', '.join(names())}")
  return emb.scene


def names() -> tuple[str, ...]:
  """Registered embodiments that have a scene (a :class:`~ucag_jax.embodiments.SceneSpec`), sorted."""
  return tuple(n for n in embodiments.names() if embodiments.get(n).scene is not None)


def view_cameras(emb: embodiments.Embodiment) -> tuple[str, ...]:
  """The scene camera names of the embodiment's views, in slot order (robot cameras prefixed)."""
  return tuple(v if v in embodiments.SCENE_CAMERAS else ROBOT_PREFIX + v for v in scene_spec(emb).views)


def table_layout(emb: embodiments.Embodiment) -> layouts.TableLayout:
  """The table of the embodiment's task family."""
  return layouts.LAYOUTS[emb.family_record.task_family]


def _set_pad_condim(spec: mujoco.MjSpec, condim: int) -> None:
  """Every geom of the pad collision class gets ``condim`` (whatever the robot MJCF says)."""
  for g in spec.geoms:
    if (g.contype, g.conaffinity) == _PAD:
      g.condim = condim


def compose(emb: embodiments.Embodiment, contacts: ContactSettings = CONTACTS) -> tuple[mujoco.MjSpec, dict]:
  """The scene's ``MjSpec`` (no keyframe yet) and ``meta`` (``layout``, ``cameras``, ``moving``)."""
  embodiment = emb.name
  sc = scene_spec(emb)
  lay = table_layout(emb)
  spec = mujoco.MjSpec()
  spec.modelname = f"{embodiment}_table"
  spec.compiler.degree = False
  spec.compiler.autolimits = True
  opt = spec.option
  opt.timestep = TIMESTEP
  opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
  opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
  opt.iterations = contacts.iterations
  opt.ls_iterations = contacts.ls_iterations
  opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
  opt.impratio = 5.0
  spec.stat.center = [lay.table_center[0], lay.table_center[1], layouts.TABLE_TOP_Z]
  spec.stat.extent = 1.5
  spec.visual.global_.offwidth = 640
  spec.visual.global_.offheight = 480
  spec.add_numeric(name="max_geom_pairs", data=[float(contacts.max_geom_pairs)])
  spec.add_numeric(name="max_contact_points", data=[float(contacts.max_contact_points)])
  _add_materials(spec)

  spec.worldbody.add_light(name="sun", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, dir=[0.3, 0.2, -1.0],
                           pos=[0, 0, 3], diffuse=[0.7, 0.7, 0.7], specular=[0.2, 0.2, 0.2], castshadow=True)
  spec.worldbody.add_light(name="fill", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, dir=[-0.4, -0.3, -0.6],
                           pos=[0, 0, 3], diffuse=[0.3, 0.3, 0.3], specular=[0, 0, 0], castshadow=False)
  _add_table(spec, lay, contacts)

  # The robot: its base site lands on the attachment frame.
  robot = mujoco.MjSpec.from_file(str(emb.mjcf_path))
  px, py, dz = sc.base_xyz_m
  frame = spec.worldbody.add_frame(pos=[px, py, layouts.TABLE_TOP_Z + dz], quat=list(yaw_quat(sc.base_yaw_rad)))
  spec.attach(robot, prefix=ROBOT_PREFIX, frame=frame)
  if contacts.pad_condim is not None:
    _set_pad_condim(spec, contacts.pad_condim)

  for obj, xy_yaw in zip(lay.objects, lay.default_xy_yaw):
    _add_object(spec, obj, xy_yaw)
  containers = [o.info.name for o in lay.objects if o.info.kind in objects.CONTAINERS]
  for i, a in enumerate(containers):
    for b in containers[i + 1:]:
      spec.add_exclude(bodyname1=a, bodyname2=b)

  front_quat = look_at_quat(lay.front_eye, lay.front_target)
  spec.worldbody.add_camera(name="front", pos=list(lay.front_eye), quat=list(front_quat), fovy=FRONT_FOVY_DEG)
  moving = None
  if emb.family_record.human:
    moving = EGO_MOUNT
    mount = spec.worldbody.add_body(name=moving, mocap=True, pos=list(layouts.EGO_EYE),
                                    quat=list(look_at_quat(layouts.EGO_EYE, layouts.EGO_TARGET)))
    mount.add_camera(name="ego", fovy=EGO_FOVY_DEG)
  meta = dict(layout=lay, cameras=view_cameras(emb), moving=moving)
  return spec, meta


def _home(spec: mujoco.MjSpec, emb: embodiments.Embodiment) -> tuple[np.ndarray, np.ndarray]:
  """Home keyframe: robot joints from the scene spec's ``home`` (others at qpos0), actuators holding them."""
  embodiment = emb.name
  m = spec.compile()
  qpos = m.qpos0.copy()
  for j, v in scene_spec(emb).home:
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
  do not edit by hand (edit ucag_jax/sim/scenes/ or the robot's SceneSpec and regenerate).

  World: z up, floor at z = 0, table top at z = {table:.2f} m. The robot's elements carry the
  prefix "{prefix}". Free objects: {objects}.
  Cameras (views in order): {cameras}; fixed "front" camera fovy {fovy:g} deg
  (K = [[f, 0, S/2], [0, f, S/2], [0, 0, 1]], f = 0.5 S / tan(fovy/2) for S x S images).
  Physics: timestep {dt:g} s, implicitfast, Newton {it} iterations / {ls} line-search iterations,
  pyramidal cones, impratio 5; control at {hz:g} Hz = {n} substeps. Finger pads condim {pad}
  friction 1.5, objects condim 3 friction 1.0: grasps are friction contacts only.
  Collision classes: pads (2, 1), table (1, 0), floor {floor}, object solid (5, 13), object
  upper walls (5, 4), visual (0, 0); container objects exclude each other.
  MJX caps: max_contact_points {mcp} per condim group, max_geom_pairs {mgp} per collision function.
-->
"""


def scene_path(embodiment: str, out_dir: pathlib.Path) -> pathlib.Path:
  return pathlib.Path(out_dir) / f"{embodiment}_table.xml"


def _with_home(embodiment: str, contacts: ContactSettings = CONTACTS) -> tuple[mujoco.MjSpec, dict]:
  """The composed spec with its "home" keyframe, compiled once (checks it)."""
  emb = embodiments.get(embodiment)
  spec, meta = compose(emb, contacts)
  qpos, ctrl = _home(spec, emb)
  key = spec.add_key(name="home", qpos=list(qpos), ctrl=list(ctrl))
  if meta["moving"] is not None:
    key.mpos = list(layouts.EGO_EYE)
    key.mquat = list(look_at_quat(layouts.EGO_EYE, layouts.EGO_TARGET))
  return spec, meta


def compile_model(embodiment: str, contacts: ContactSettings = CONTACTS) -> mujoco.MjModel:
  """The scene model of a registered embodiment, composed and compiled in memory (no file).

  ``contacts``: other solver / contact settings (e.g. :data:`LEGACY_CONTACTS`, to compare).
  """
  spec, _ = _with_home(embodiment, contacts)
  return spec.compile()


def build_xml(embodiment: str, contacts: ContactSettings = CONTACTS) -> str:
  """The scene MJCF text of one embodiment (what :func:`build_all` writes; ``contacts``: other settings)."""
  spec, meta = _with_home(embodiment, contacts)
  m = spec.compile()
  pad = "/".join(sorted({str(m.geom_condim[g]) for g in range(m.ngeom)
                         if (m.geom_contype[g], m.geom_conaffinity[g]) == _PAD}))
  header = _HEADER.format(name=f"{embodiment}_table", robot=embodiment, table=layouts.TABLE_TOP_Z, prefix=ROBOT_PREFIX,
                          objects=", ".join(o.info.name for o in meta["layout"].objects),
                          cameras=", ".join(meta["cameras"]), fovy=FRONT_FOVY_DEG, dt=TIMESTEP, hz=CONTROL_HZ,
                          n=N_SUBSTEPS, it=contacts.iterations, ls=contacts.ls_iterations, pad=pad,
                          floor=str(_FLOOR if contacts.floor_collides else _VISUAL),
                          mcp=contacts.max_contact_points, mgp=contacts.max_geom_pairs)
  return header + spec.to_xml()
