"""The composed scene: :class:`Scene` (model plus the names task code needs), its
:class:`SceneStatic` arrays, and :func:`get_scene`."""

from __future__ import annotations

import dataclasses
import functools
import pathlib
from typing import Iterable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from ucag_jax import _pytree
from ucag_jax import anchors
from ucag_jax import embodiments
from ucag_jax import families
from ucag_jax import kinematics
from ucag_jax.sim.scenes import compose
from ucag_jax.sim.scenes import layouts
from ucag_jax.sim.scenes import objects

@_pytree.dataclass
class SceneStatic:
  """The arrays of a scene that task code reads, as a pytree (jit/vmap friendly).

  Shapes: O objects, R regions, M manipulators, S grasp sites.

  Attributes:
    table_top_z: ``()`` m.
    table_lo, table_hi: ``(2,)`` xy extent of the table top (world, m).
    region_lo, region_hi: ``(R, 2)`` named xy boxes (world, m).
    obj_half: ``(O, 3)`` bounding-box half sizes (m).
    obj_support_z, obj_wall_top_z: ``(O,)`` see :class:`objects.ObjectInfo` (m).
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
    family: the embodiment's family (name).
    model: compiled ``mujoco.MjModel`` (loaded from ``xml_path``).
    xml_path: the scene MJCF; None for a scene composed in memory (a robot
      registered at run time, not in ``assets/scenes``).
    robot_prefix: prefix of every robot element name inside the scene.
    objects: free-object body names, in ``SceneStatic`` / ``TaskParams`` order.
    object_info: one :class:`objects.ObjectInfo` per object.
    cameras: the K views in order (slot 0 is the main view).
    moving_camera_body: mocap body carrying the egocentric camera, else None.
    table_top_z: m.
    regions: ``{name: ((x_lo, y_lo), (x_hi, y_hi))}`` world-frame xy boxes.
    grasp_sites: per manipulator (left first), the sites whose mean is its
      grasp point.
    home_qpos: ``(nq,)`` keyframe "home": robot home pose, objects at their
      default placement.
    home_ctrl: ``(nu,)`` actuator targets that hold the home pose.
    emb: the registered :class:`~ucag_jax.embodiments.Embodiment` (its scene
      spec included).
  """

  name: str
  embodiment: str
  family: str
  model: mujoco.MjModel
  xml_path: pathlib.Path | None
  robot_prefix: str
  objects: tuple[str, ...]
  object_info: tuple[objects.ObjectInfo, ...]
  cameras: tuple[str, ...]
  moving_camera_body: str | None
  table_top_z: float
  table_xy: tuple[tuple[float, float], tuple[float, float]]
  regions: dict
  grasp_sites: tuple[tuple[str, ...], ...]
  home_qpos: np.ndarray
  home_ctrl: np.ndarray
  emb: embodiments.Embodiment

  @property
  def family_record(self) -> families.Family:
    """The robot's :class:`~ucag_jax.families.Family`."""
    return self.emb.family_record

  # ---- timing --------------------------------------------------------------------------
  @property
  def timestep(self) -> float:
    return float(self.model.opt.timestep)

  @property
  def n_substeps(self) -> int:
    return compose.N_SUBSTEPS

  @property
  def control_dt(self) -> float:
    return self.timestep * compose.N_SUBSTEPS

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
    return anchors.robot_geometry(self.emb, self.model, prefix=self.robot_prefix)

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



def grasp_sites(emb: embodiments.Embodiment) -> tuple[tuple[str, ...], ...]:
  """Per manipulator, the scene sites whose mean is its grasp point."""
  if emb.family_record.human:
    # MediaPipe kp04 (thumb tip) and kp08 (index tip): the human p1 (anchors.human_anchors).
    return ((compose.ROBOT_PREFIX + emb.keypoint_sites[4], compose.ROBOT_PREFIX + emb.keypoint_sites[8]),)
  return tuple((compose.ROBOT_PREFIX + m.p1_site,) for m in emb.manipulators)


def get_scene(embodiment: str) -> Scene:
  """The tabletop :class:`Scene` of a registered embodiment (cached per registration).

  A built-in's (:data:`~.compose.SCENE_EMBODIMENTS`) is loaded from
  ``assets/scenes``; any other robot registered with a scene spec is composed
  and compiled in memory.

  Raises:
    KeyError: for a name without a scene, listing the known ones.
  """
  emb = embodiments.get(embodiment) if embodiment in embodiments.names() else None
  if emb is None or emb.scene is None:
    raise KeyError(f"no scene for embodiment {embodiment!r}; scenes exist for: {', '.join(compose.names())}")
  return _scene_of(emb)


@functools.lru_cache(maxsize=None)
def _scene_of(emb: embodiments.Embodiment) -> Scene:
  embodiment = emb.name
  if embodiment in compose.SCENE_EMBODIMENTS:
    path = compose.scene_path(embodiment, compose.SCENES_DIR)
    if not path.is_file():
      raise FileNotFoundError(f"{path} is missing; run ucag_jax.sim.scenes.build_all() to generate it")
    model = mujoco.MjModel.from_xml_path(str(path))
  else:
    path, model = None, compose.compile_model(embodiment)
  lay = compose.table_layout(emb)
  key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
  (cx, cy), (hx, hy) = lay.table_center, lay.table_half
  return Scene(
      name=f"{embodiment}_table", embodiment=embodiment, family=emb.family, model=model, xml_path=path,
      robot_prefix=compose.ROBOT_PREFIX, objects=tuple(o.info.name for o in lay.objects),
      object_info=tuple(o.info for o in lay.objects), cameras=compose.view_cameras(emb),
      moving_camera_body=compose.EGO_MOUNT if emb.family_record.human else None,
      table_top_z=layouts.TABLE_TOP_Z, table_xy=((cx - hx, cy - hy), (cx + hx, cy + hy)),
      regions={n: (tuple(lo), tuple(hi)) for n, lo, hi in lay.regions}, grasp_sites=grasp_sites(emb),
      home_qpos=model.key_qpos[key].copy(), home_ctrl=model.key_ctrl[key].copy(), emb=emb)


def build_all(out_dir: str | pathlib.Path = compose.SCENES_DIR,
              names: Iterable[str] | None = None) -> list[pathlib.Path]:
  """Regenerate ``<out_dir>/<embodiment>_table.xml`` for the built-in embodiments; returns the paths."""
  out_dir = pathlib.Path(out_dir)
  out_dir.mkdir(parents=True, exist_ok=True)
  paths = []
  for name in (names or compose.SCENE_EMBODIMENTS):
    path = compose.scene_path(name, out_dir)
    path.write_text(compose.build_xml(name))
    paths.append(path)
  if out_dir.resolve() == compose.SCENES_DIR.resolve():
    _scene_of.cache_clear()
  return paths


