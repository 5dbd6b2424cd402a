"""Language-conditioned tabletop tasks: randomised layouts and state-based success checks.

A :class:`Task` samples a layout (initial free-joint poses of every object of
the scene plus the task's integer choices: which cube, which side, ...) with
a pure, jittable ``sample(key, scene)``; renders an instruction on the host;
and checks success from the state with a jittable ``success(scene, params,
qpos)`` that accepts MJX ``data.qpos`` and C MuJoCo's NumPy ``qpos`` alike.

>>> import jax
>>> from ucag_jax.sim import scenes, tasks
>>> task = tasks.get_task("stack_cubes")
>>> params = jax.vmap(task.sample)(jax.random.split(jax.random.key(0), 8))  # 8 layouts
>>> params.object_qpos.shape, params.choice.shape
((8, 5, 7), (8, 2))
>>> p = jax.tree.map(lambda x: x[0], params)
>>> task.instruction(p)  # doctest: +SKIP
'stack the green cube on the red cube'
>>> scene = scenes.get_scene("panda")
>>> bool(task.success(scene, p, task.reset_qpos(scene, p)))
False
>>> bool(task.success(scene, p, tasks.place_success_state(task, p, scene)))
True

Scenes of one family share their world-frame layout (panda and human_hand;
aloha and arx), so params sampled once are valid in every scene of the
family; ``sample(key)`` without a scene uses the family's reference scene.

Tasks per family (``tasks_for``):

* single arm (panda) and human hand: ``pick_cube``, ``place_cube_on_plate``,
  ``push_cube``, ``stack_cubes``, and ``pick_bread`` (demonstrated only by
  the human hand, evaluated on robots: :attr:`Task.demo_embodiments`);
* bimanual (aloha, arx): ``handover_block``, ``lift_tray``,
  ``place_cube_side_plate``, ``cubes_in_box``;
* humanoid (gr1): ``tray_to_plate``, ``lift_object``, ``object_in_box``,
  ``handover_object``.

Sides are the robot's (the human's) own: "left" is +y for the single arm,
the human hand and the humanoid, and the -x arm of the bimanual rig.

Success thresholds: lifted = the object's centre at least :data:`LIFT_M`
above its resting height on the table; held by a manipulator = lifted and
within :data:`HOLD_DIST_M` of that manipulator's grasp point (p1; for the
human hand the thumb-index midpoint); released by the other = farther than
:data:`RELEASE_DIST_M`; on a plate / cube / tray = centre inside its inner
footprint at resting height (:data:`REST_TOL_M`); in the box = centre inside
the walls, bottom between the floor and the rim; resting = speed below :data:`REST_SPEED_M_S` (checked
only when ``qvel`` is given).

Shapes: O objects of the scene, C = :data:`MAX_CHOICES` choice slots.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from ucag_jax import _pytree
from ucag_jax import embodiments
from ucag_jax import geometry
from ucag_jax.sim import scenes as scenes_lib

LIFT_M = 0.05
HOLD_DIST_M = 0.07
RELEASE_DIST_M = 0.10
HANDLE_DIST_M = 0.05
REST_TOL_M = 0.012
REST_SPEED_M_S = 0.05
LEVEL_COS = float(np.cos(np.deg2rad(20.0)))  # a lifted tray tilts less than 20 deg
MARGIN_M = 0.01  # free gap between objects at reset
N_CANDIDATES = 128  # layout candidates drawn per object
MAX_CHOICES = 2
SIDES = ("left", "right")
OTHER_SIDE = {"left": "right", "right": "left"}
LIFTED_STATE_M = 0.12  # how high place_success_state lifts a held object

_REFERENCE = {"single_arm": "panda", "bimanual": "aloha", "humanoid": "gr1"}
_EMBODIMENT_TASK_FAMILY = {"single_arm": "single_arm", "human_hand": "single_arm", "bimanual": "bimanual",
                           "humanoid": "humanoid"}


@_pytree.dataclass
class TaskParams:
  """One episode's layout and choices (a pytree: ``jax.vmap(task.sample)`` batches it).

  Attributes:
    object_qpos: ``(O, 7)`` initial free-joint qpos of every scene object
      (position xyz in m, then quaternion wxyz), in ``scene.objects`` order.
    choice: ``(C,)`` int32 task choices (meaning per task, e.g. ``[cube,
      plate]``); unused slots are 0.
  """

  object_qpos: jax.Array
  choice: jax.Array


# ---- layout sampling (jittable) ------------------------------------------------------------


def _extent(half_xy: jax.Array, yaw: jax.Array) -> jax.Array:
  """``(*, 2)`` world-axis half extents of a box of half sizes ``(2,)`` turned by ``yaw (*,)``."""
  c, s = jnp.abs(jnp.cos(yaw)), jnp.abs(jnp.sin(yaw))
  return jnp.stack([c * half_xy[0] + s * half_xy[1], s * half_xy[0] + c * half_xy[1]], axis=-1)


def sample_layout(key: jax.Array, st: scenes_lib.SceneStatic, lo: jax.Array, hi: jax.Array, yaw_lo: jax.Array,
                  yaw_hi: jax.Array, support: Sequence[int], order: Sequence[int],
                  margin: float = MARGIN_M, n_candidates: int = N_CANDIDATES) -> jax.Array:
  """Non-overlapping object poses, ``(O, 7)`` free-joint qpos.

  Objects are placed one at a time in ``order``; each draws ``n_candidates``
  positions uniformly in its box and yaws in its range, and keeps the first
  candidate whose yaw-rotated bounding box clears every object already placed
  on the same surface by ``margin`` (else the candidate with the largest
  clearance). A fixed number of draws keeps the shapes static under ``jit``.

  Args:
    key: PRNG key.
    st: the scene's arrays.
    lo, hi: ``(O, 2)`` box for each object's centre: world xy on the table,
      or in the support's body frame for an object resting on another.
    yaw_lo, yaw_hi: ``(O,)`` yaw range (rad): world yaw on the table, yaw
      relative to the support otherwise.
    support: static, per object the index of the object it rests on, or -1
      for the table. A support is placed before what rests on it.
    order: static placement order (every object once).
  """
  n_obj = len(st.object_names)
  half = jnp.asarray(st.obj_half)
  xy, yaw, ext = [None] * n_obj, [None] * n_obj, [None] * n_obj
  # One draw for everything (one PRNG call keeps the compiled program small).
  u_all = jax.random.uniform(key, (n_obj, n_candidates, 3), dtype=lo.dtype)
  placed: list[int] = []
  for i in order:
    u = u_all[i]
    local_xy = lo[i] + (hi[i] - lo[i]) * u[:, :2]
    local_yaw = yaw_lo[i] + (yaw_hi[i] - yaw_lo[i]) * u[:, 2]
    s = support[i]
    if s < 0:
      xy_c, yaw_c = local_xy, local_yaw
    else:
      if xy[s] is None:
        raise ValueError(f"object {st.object_names[s]!r} must be placed before what rests on it")
      c, sn = jnp.cos(yaw[s]), jnp.sin(yaw[s])
      xy_c = xy[s] + jnp.stack([c * local_xy[:, 0] - sn * local_xy[:, 1],
                                sn * local_xy[:, 0] + c * local_xy[:, 1]], axis=-1)
      yaw_c = yaw[s] + local_yaw
    ext_c = _extent(half[i, :2], yaw_c)
    clearance = jnp.full((n_candidates,), jnp.inf, dtype=lo.dtype)
    for j in placed:
      if support[j] != s:  # different surfaces: separated by their supports
        continue
      gap = jnp.abs(xy_c - xy[j]) - (ext_c + ext[j])  # boxes are apart if apart along x OR y
      clearance = jnp.minimum(clearance, jnp.max(gap, axis=-1))
    ok = clearance >= margin
    best = jnp.where(jnp.any(ok), jnp.argmax(ok), jnp.argmax(clearance))
    xy[i], yaw[i], ext[i] = xy_c[best], yaw_c[best], ext_c[best]
    placed.append(i)
  if sorted(placed) != list(range(n_obj)):
    raise ValueError(f"order {tuple(order)} must list every object once")
  z = [None] * n_obj
  for i in order:
    s = support[i]
    base = st.table_top_z if s < 0 else z[s] + st.obj_support_z[s]
    z[i] = base + half[i, 2]
  pos = jnp.stack([jnp.concatenate([xy[i], z[i][None]]) for i in range(n_obj)])
  yaws = jnp.stack(yaw)
  quat = jnp.stack([jnp.cos(0.5 * yaws), jnp.zeros_like(yaws), jnp.zeros_like(yaws), jnp.sin(0.5 * yaws)], -1)
  return jnp.concatenate([pos, quat], axis=-1)


class _LayoutBuilder:
  """Per-object region / yaw arrays for :func:`sample_layout`, filled by name."""

  def __init__(self, st: scenes_lib.SceneStatic):
    self.st = st
    n = len(st.object_names)
    self.lo = [None] * n
    self.hi = [None] * n
    self.yaw = [(0.0, 0.0)] * n
    self.support = [-1] * n

  def region(self, name: str) -> tuple[jax.Array, jax.Array]:
    r = self.st.region_index(name)
    return jnp.asarray(self.st.region_lo[r]), jnp.asarray(self.st.region_hi[r])

  def on_table(self, obj: str, region, yaw=(-np.pi / 4, np.pi / 4)):
    """``region`` is a region name or a traced ``(lo, hi)`` pair."""
    i = self.st.object_index(obj)
    lo, hi = self.region(region) if isinstance(region, str) else region
    self.lo[i], self.hi[i], self.yaw[i] = lo, hi, yaw

  def on(self, obj: str, support: str, lo, hi, yaw=(0.0, 0.0)):
    i = self.st.object_index(obj)
    self.lo[i], self.hi[i], self.yaw[i] = jnp.asarray(lo, jnp.float32), jnp.asarray(hi, jnp.float32), yaw
    self.support[i] = self.st.object_index(support)

  def sample(self, key, order: Sequence[str], tray_choice=(None, None)) -> jax.Array:
    """Sample the layout. ``tray_choice = (index, {obj: (lo, hi[, yaw])})``: object
    ``_HU_OBJECTS[index]`` (traced) rests on the tray in the given local box (and
    yaw range relative to the tray, default +-0.05 rad) instead; both variants are
    sampled and the chosen one kept (static shapes)."""
    missing = [n for n, lo in zip(self.st.object_names, self.lo) if lo is None]
    if missing:
      raise ValueError(f"no placement for {missing}")
    lo = jnp.stack([jnp.asarray(x, jnp.float32) for x in self.lo])
    hi = jnp.stack([jnp.asarray(x, jnp.float32) for x in self.hi])
    yaw = np.asarray(self.yaw, np.float32)
    idx = [self.st.object_index(n) for n in order]
    which, local = tray_choice
    if which is None:
      return sample_layout(key, self.st, lo, hi, jnp.asarray(yaw[:, 0]), jnp.asarray(yaw[:, 1]),
                           tuple(self.support), idx)
    tray = self.st.object_index("tray")
    variants = []
    for i, (l_lo, l_hi, *l_yaw) in local.items():
      support = list(self.support)
      support[i] = tray
      v_lo, v_hi, v_yaw = lo.at[i].set(l_lo), hi.at[i].set(l_hi), yaw.copy()
      v_yaw[i] = l_yaw[0] if l_yaw else (-0.05, 0.05)
      variants.append(sample_layout(key, self.st, v_lo, v_hi, jnp.asarray(v_yaw[:, 0]), jnp.asarray(v_yaw[:, 1]),
                                    tuple(support), idx))
    return jnp.stack(variants)[which]


def _select(index: jax.Array, options: Sequence[tuple[jax.Array, jax.Array]]) -> tuple[jax.Array, jax.Array]:
  """The ``(lo, hi)`` region ``options[index]`` for a traced integer ``index``."""
  lo = jnp.stack([o[0] for o in options])
  hi = jnp.stack([o[1] for o in options])
  return lo[index], hi[index]


# ---- state predicates (jittable; one state) ------------------------------------------------------


class _State:
  """Object poses and grasp points of one state, with the predicates tasks combine."""

  def __init__(self, st: scenes_lib.SceneStatic, qpos, qvel=None):
    self.st = st
    poses = st.object_poses(qpos)
    self.pos = poses[:, :3]
    self.R = jax.vmap(geometry.quat_to_matrix)(geometry.quat_normalize(poses[:, 3:]))
    self.grasp = st.grasp_points(qpos)
    self.speed = None if qvel is None else st.object_speeds(qvel)

  def i(self, name: str) -> int:
    return self.st.object_index(name)

  def _local(self, a: int, b: int) -> jax.Array:
    """Position of object a in object b's body frame, ``(3,)``."""
    return self.R[b].T @ (self.pos[a] - self.pos[b])

  def rest_height(self, a: int) -> jax.Array:
    return self.pos[a, 2] - (self.st.table_top_z + self.st.obj_half[a, 2])

  def lifted(self, a: int) -> jax.Array:
    return self.rest_height(a) >= LIFT_M

  def resting(self, a: int) -> jax.Array:
    return jnp.asarray(True) if self.speed is None else self.speed[a] <= REST_SPEED_M_S

  def on_table(self, a: int) -> jax.Array:
    xy = self.pos[a, :2]
    inside = jnp.all((xy >= self.st.table_lo) & (xy <= self.st.table_hi))
    return inside & (jnp.abs(self.rest_height(a)) <= REST_TOL_M)

  def in_region(self, a: int, region: str) -> jax.Array:
    r = self.st.region_index(region)
    xy = self.pos[a, :2]
    return jnp.all((xy >= self.st.region_lo[r]) & (xy <= self.st.region_hi[r]))

  def on(self, a: int, b: int) -> jax.Array:
    """a rests on b: centre over b's inner footprint at resting height (b upright)."""
    d = self._local(a, b)
    inside = jnp.all(jnp.abs(d[:2]) <= self.st.obj_inner_half[b])
    height = jnp.abs(d[2] - (self.st.obj_support_z[b] + self.st.obj_half[a, 2])) <= REST_TOL_M
    return inside & height

  def inside(self, a: int, box: int) -> jax.Array:
    """a is in the open box: centre within the walls, its bottom between the floor and the rim
    (tall objects stick out; a cube on a cube in the box still counts)."""
    d = self._local(a, box)
    xy_in = jnp.all(jnp.abs(d[:2]) <= self.st.obj_inner_half[box])
    bottom = d[2] - self.st.obj_half[a, 2]
    z_in = (bottom >= self.st.obj_support_z[box] - REST_TOL_M) & (bottom <= self.st.obj_wall_top_z[box] - 0.005)
    return xy_in & z_in

  def near_grasp(self, p: jax.Array, m: int, radius: float) -> jax.Array:
    # Squared distances: no sqrt, so no NaN gradient at zero distance.
    d = p - self.grasp[m]
    return jnp.sum(d * d) <= radius * radius

  def held_by(self, a: int, m: int) -> jax.Array:
    return self.lifted(a) & self.near_grasp(self.pos[a], m, HOLD_DIST_M)

  def released_by(self, a: int, m: int) -> jax.Array:
    return ~self.near_grasp(self.pos[a], m, RELEASE_DIST_M)

  def handle(self, a: int, k: int) -> jax.Array:
    return self.pos[a] + self.R[a] @ self.st.obj_handles[a, k]

  def level(self, a: int) -> jax.Array:
    return self.R[a][2, 2] >= LEVEL_COS


# ---- host-side helpers for success states -----------------------------------------------------------


def _reach(scene: scenes_lib.Scene, qpos: np.ndarray, targets: dict[int, np.ndarray], iters: int = 300,
           tol: float = 2e-3) -> np.ndarray:
  """Damped least-squares IK: move manipulators' grasp points to world targets ``{m: (3,)}``."""
  m = scene.model
  emb = embodiments.get(scene.embodiment)
  d = mujoco.MjData(m)
  d.qpos[:] = qpos
  jac = np.zeros((3, m.nv))
  for _ in range(iters):
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    err_max = 0.0
    for man, target in targets.items():
      if emb.family == "human_hand":
        joints = ("hand_tx", "hand_ty", "hand_tz")
      else:
        joints = emb.manipulators[man].arm_joints
      jids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, scene.robot_prefix + j) for j in joints]
      sids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s) for s in scene.grasp_sites[man]]
      p = np.mean([d.site_xpos[s] for s in sids], axis=0)
      J = np.zeros((3, len(jids)))
      for s in sids:
        mujoco.mj_jacSite(m, d, jac, None, s)
        J += jac[:, m.jnt_dofadr[jids]] / len(sids)
      e = np.asarray(target) - p
      err_max = max(err_max, float(np.linalg.norm(e)))
      dq = J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(3), e)
      for jid, v in zip(jids, dq):
        a = m.jnt_qposadr[jid]
        d.qpos[a] = np.clip(d.qpos[a] + v, *m.jnt_range[jid]) if m.jnt_limited[jid] else d.qpos[a] + v
    if err_max < tol * 0.1:
      break
  mujoco.mj_kinematics(m, d)
  if err_max > tol:
    raise RuntimeError(f"{scene.name}: IK did not reach {targets} (error {err_max:.4f} m)")
  return d.qpos.copy()


def _grasp_points_np(scene: scenes_lib.Scene, qpos: np.ndarray) -> np.ndarray:
  """``(M, 3)`` grasp points by C MuJoCo kinematics (host side)."""
  d = mujoco.MjData(scene.model)
  d.qpos[:] = qpos
  mujoco.mj_kinematics(scene.model, d)
  sid = lambda s: mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_SITE, s)
  return np.array([np.mean([d.site_xpos[sid(s)] for s in group], axis=0) for group in scene.grasp_sites])


def _lift_held(scene: scenes_lib.Scene, qpos: np.ndarray, obj: str, man: int, height: float = LIFTED_STATE_M,
               ik: bool = True) -> np.ndarray:
  """``qpos`` with ``obj`` lifted at manipulator ``man``'s grasp point.

  The robot keeps its home pose when its grasp point is already high enough
  (``ik=False`` or the home grasp point is lifted); otherwise IK brings it
  above the object's start.
  """
  st = scene.static
  i = st.object_index(obj)
  a = st.object_qpos_adr[i]
  rest_z = scene.table_top_z + st.obj_half[i, 2]
  g = _grasp_points_np(scene, qpos)[man]
  if g[2] - rest_z < LIFT_M + 0.02:
    if not ik:
      raise RuntimeError("grasp point too low and IK disabled")
    target = np.array([qpos[a], qpos[a + 1], rest_z + height])
    qpos = _reach(scene, qpos, {man: target})
    g = _grasp_points_np(scene, qpos)[man]
  out = qpos.copy()
  out[a:a + 3] = g
  return out


def _set_pose(scene: scenes_lib.Scene, qpos: np.ndarray, obj: str, pos, quat) -> np.ndarray:
  a = scene.static.object_qpos_adr[scene.static.object_index(obj)]
  out = qpos.copy()
  out[a:a + 3] = pos
  out[a + 3:a + 7] = quat
  return out


def _pose(scene: scenes_lib.Scene, qpos: np.ndarray, obj: str) -> tuple[np.ndarray, np.ndarray]:
  a = scene.static.object_qpos_adr[scene.static.object_index(obj)]
  return qpos[a:a + 3].copy(), qpos[a + 3:a + 7].copy()


def _put_on(scene: scenes_lib.Scene, qpos: np.ndarray, obj: str, support: str,
            offset_xy=(0.0, 0.0)) -> np.ndarray:
  """Place ``obj`` resting on ``support`` (or on its floor, for the box) at a body-frame xy offset."""
  st = scene.static
  i, k = st.object_index(obj), st.object_index(support)
  p, q = _pose(scene, qpos, support)
  R = np.zeros(9)
  mujoco.mju_quat2Mat(R, q)
  local = np.array([offset_xy[0], offset_xy[1], st.obj_support_z[k] + st.obj_half[i, 2]])
  return _set_pose(scene, qpos, obj, p + R.reshape(3, 3) @ local, q)


# ---- tasks -------------------------------------------------------------------------------------------------


def _scene_static(scene, family: str) -> scenes_lib.SceneStatic:
  if scene is None:
    return scenes_lib.get_scene(_REFERENCE[family]).static
  if isinstance(scene, scenes_lib.Scene):
    return scene.static
  return scene


def _colour(obj: str) -> str:
  return obj.split("_", 1)[1]


@dataclasses.dataclass(frozen=True)
class Task(abc.ABC):
  """A language-conditioned task (pure data plus methods; shared by the scenes of a family).

  Attributes:
    name: registry key.
    family: task family: ``"single_arm"`` (panda and human hand),
      ``"bimanual"`` or ``"humanoid"``.
    template: the canonical instruction, e.g. ``"pick up the {colour} cube"``.
    paraphrases: training instructions (the template first), ``str.format``
      templates over the words of :meth:`words`.
    heldout_paraphrases: instructions kept out of training (language perturbation).
    demo_embodiments: embodiments whose demonstrations of this task exist
      in training data; any embodiment of the family may be evaluated on it.
  """

  name: str
  family: str
  template: str
  paraphrases: tuple[str, ...]
  heldout_paraphrases: tuple[str, ...]
  demo_embodiments: tuple[str, ...]

  # -- to override ----------------------------------------------------------------------------------------
  def _choice(self, key: jax.Array) -> jax.Array:
    """``(C,)`` int32 choices."""
    return jnp.zeros((MAX_CHOICES,), jnp.int32)

  @abc.abstractmethod
  def _layout(self, key: jax.Array, st: scenes_lib.SceneStatic, choice: jax.Array) -> jax.Array:
    """``(O, 7)`` initial object qpos for these choices (jittable)."""

  def words(self, choice: np.ndarray) -> dict[str, str]:
    """Words filling the instruction templates for these choices."""
    return {}

  def nouns(self) -> tuple[str, ...]:
    """Nouns every instruction of this task contains."""
    return ()

  def named_objects(self, choice: np.ndarray) -> tuple[str, ...]:
    """Scene objects the instruction names for these choices, the one acted on first (the
    grounding target: where the policy must look). Host side."""
    return ()

  @abc.abstractmethod
  def _success(self, s: _State, choice: jax.Array) -> jax.Array:
    """``()`` bool success of the state ``s`` (jittable)."""

  @abc.abstractmethod
  def _success_state(self, scene: scenes_lib.Scene, qpos: np.ndarray, choice: np.ndarray) -> np.ndarray:
    """A ``qpos`` in which the task is solved (host side; for tests)."""

  # -- public ---------------------------------------------------------------------------------------------------
  @property
  def reference_embodiment(self) -> str:
    """The scene ``sample`` uses when none is given."""
    return _REFERENCE[self.family]

  def sample(self, key: jax.Array, scene=None) -> TaskParams:
    """A random layout and choices (jittable, vmappable over ``key``).

    Args:
      key: PRNG key; the same key gives the same params.
      scene: a :class:`~ucag_jax.sim.scenes.Scene` or its ``static``; default
        the family's reference scene (layouts are shared within a family).
    """
    st = _scene_static(scene, self.family)
    k_choice, k_layout = jax.random.split(key)
    choice = self._choice(k_choice)
    return TaskParams(object_qpos=self._layout(k_layout, st, choice), choice=choice)

  def instruction(self, params: TaskParams, paraphrase_idx: int = 0, heldout: bool = False) -> str:
    """The instruction text (host side); ``paraphrase_idx`` wraps around the set."""
    pool = self.heldout_paraphrases if heldout else self.paraphrases
    return pool[int(paraphrase_idx) % len(pool)].format(**self.words(np.asarray(params.choice)))

  def instructions(self, params: TaskParams, heldout: bool = False) -> tuple[str, ...]:
    """Every paraphrase of the set for these params."""
    pool = self.heldout_paraphrases if heldout else self.paraphrases
    return tuple(self.instruction(params, i, heldout) for i in range(len(pool)))

  def keywords(self, params: TaskParams) -> tuple[str, ...]:
    """Words every instruction for these params contains (object, colour, side)."""
    return tuple(self.words(np.asarray(params.choice)).values()) + self.nouns()

  def success(self, scene, params: TaskParams, qpos: jax.Array, qvel: jax.Array | None = None) -> jax.Array:
    """``()`` bool: is the task solved in this state? Jittable; vmap at the call site.

    Args:
      scene: :class:`~ucag_jax.sim.scenes.Scene` or its ``static`` pytree.
      params: this episode's :class:`TaskParams`.
      qpos: ``(nq,)`` model positions (MJX ``data.qpos`` or C ``MjData.qpos``).
      qvel: optional ``(nv,)``; when given, placed objects must also be at rest.
    """
    st = _scene_static(scene, self.family)
    return jnp.asarray(self._success(_State(st, qpos, qvel), jnp.asarray(params.choice)), bool)

  def reset_qpos(self, scene: scenes_lib.Scene, params: TaskParams) -> np.ndarray:
    """``(nq,)`` robot at home, objects at ``params.object_qpos`` (host side)."""
    return scene.with_objects(scene.home_qpos, np.asarray(params.object_qpos))


def place_success_state(task: Task, params: TaskParams, scene: scenes_lib.Scene) -> np.ndarray:
  """A ``qpos (nq,)`` in which ``task`` is solved, built from ``params``' layout (host side).

  Objects are put where the task wants them (on the plate, in the box, ...);
  for held objects the robot is moved by IK (C MuJoCo) when its home pose
  does not already hold the grasp point high enough, and the object is put
  at the grasp point. A kinematic state, not a physically settled one.
  """
  qpos = task.reset_qpos(scene, params)
  return task._success_state(scene, qpos, np.asarray(params.choice))


# ---- single arm (panda, human hand) ---------------------------------------------------------------------------

_PLATE_YAW = (-0.3, 0.3)  # square plates: small turns keep their footprint compact
_SA_CUBES = ("cube_red", "cube_green")
_SA_PLATES = ("plate_blue", "plate_yellow")


def _single_arm_layout(key, st, push_cube: jax.Array | None = None) -> jax.Array:
  b = _LayoutBuilder(st)
  for p in _SA_PLATES:
    b.on_table(p, "workspace", yaw=_PLATE_YAW)
  b.on_table("bread", "workspace", yaw=(-np.pi / 2, np.pi / 2))
  for k, c in enumerate(_SA_CUBES):
    if push_cube is None:
      b.on_table(c, "workspace")
    else:  # the cube to push starts in the middle, clear of both target regions
      b.on_table(c, _select((push_cube == k).astype(jnp.int32), [b.region("workspace"), b.region("centre")]))
  # Big objects first; for pushing, the cubes first (the pushed one's region is small).
  order = _SA_PLATES + ("bread",) + _SA_CUBES if push_cube is None else _SA_CUBES + _SA_PLATES + ("bread",)
  return b.sample(key, order)


@dataclasses.dataclass(frozen=True)
class PickCube(Task):
  """choice ``[cube]``."""

  def _choice(self, key):
    return jnp.array([jax.random.randint(key, (), 0, len(_SA_CUBES)), 0], jnp.int32)

  def _layout(self, key, st, choice):
    return _single_arm_layout(key, st)

  def words(self, choice):
    return {"colour": _colour(_SA_CUBES[int(choice[0])])}

  def nouns(self):
    return ("cube",)

  def named_objects(self, choice):
    return (_SA_CUBES[int(choice[0])],)

  def _success(self, s, choice):
    held = jnp.stack([s.held_by(s.i(c), 0) for c in _SA_CUBES])
    return held[choice[0]]

  def _success_state(self, scene, qpos, choice):
    return _lift_held(scene, qpos, _SA_CUBES[int(choice[0])], 0)


def _cube_on_plate(s: _State, cubes, plates, choice: jax.Array) -> jax.Array:
  """``()`` bool: cube ``cubes[choice[0]]`` rests on plate ``plates[choice[1]]`` (jittable choice)."""
  ok = jnp.stack([jnp.stack([s.on(s.i(c), s.i(p)) & s.resting(s.i(c)) for p in plates]) for c in cubes])
  return ok[choice[0], choice[1]]


@dataclasses.dataclass(frozen=True)
class PlaceCubeOnPlate(Task):
  """choice ``[cube, plate]``."""

  def _choice(self, key):
    k1, k2 = jax.random.split(key)
    return jnp.array([jax.random.randint(k1, (), 0, len(_SA_CUBES)), jax.random.randint(k2, (), 0, len(_SA_PLATES))],
                     jnp.int32)

  def _layout(self, key, st, choice):
    return _single_arm_layout(key, st)

  def words(self, choice):
    return {"colour": _colour(_SA_CUBES[int(choice[0])]), "plate_colour": _colour(_SA_PLATES[int(choice[1])])}

  def nouns(self):
    return ("cube", "plate")

  def named_objects(self, choice):
    return (_SA_CUBES[int(choice[0])], _SA_PLATES[int(choice[1])])

  def _success(self, s, choice):
    return _cube_on_plate(s, _SA_CUBES, _SA_PLATES, choice)

  def _success_state(self, scene, qpos, choice):
    return _put_on(scene, qpos, _SA_CUBES[int(choice[0])], _SA_PLATES[int(choice[1])])


@dataclasses.dataclass(frozen=True)
class PushCube(Task):
  """choice ``[cube, side]``; success: the cube rests on the table inside that side's target region."""

  def _choice(self, key):
    k1, k2 = jax.random.split(key)
    return jnp.array([jax.random.randint(k1, (), 0, len(_SA_CUBES)), jax.random.randint(k2, (), 0, 2)], jnp.int32)

  def _layout(self, key, st, choice):
    return _single_arm_layout(key, st, push_cube=choice[0])

  def words(self, choice):
    return {"colour": _colour(_SA_CUBES[int(choice[0])]), "side": SIDES[int(choice[1])]}

  def nouns(self):
    return ("cube",)

  def named_objects(self, choice):
    return (_SA_CUBES[int(choice[0])],)

  def _success(self, s, choice):
    ok = jnp.stack([jnp.stack([s.in_region(s.i(c), f"target_{side}") & s.on_table(s.i(c)) & s.resting(s.i(c))
                               for side in SIDES]) for c in _SA_CUBES])
    return ok[choice[0], choice[1]]

  def _success_state(self, scene, qpos, choice):
    cube = _SA_CUBES[int(choice[0])]
    lo, hi = scene.regions[f"target_{SIDES[int(choice[1])]}"]
    xy = 0.5 * (np.asarray(lo) + np.asarray(hi))
    p, q = _pose(scene, qpos, cube)
    return _set_pose(scene, qpos, cube, [xy[0], xy[1], p[2]], q)


@dataclasses.dataclass(frozen=True)
class StackCubes(Task):
  """choice ``[top cube, bottom cube]`` (distinct)."""

  def _choice(self, key):
    top = jax.random.randint(key, (), 0, len(_SA_CUBES))
    return jnp.array([top, (top + 1) % len(_SA_CUBES)], jnp.int32)

  def _layout(self, key, st, choice):
    return _single_arm_layout(key, st)

  def words(self, choice):
    return {"colour": _colour(_SA_CUBES[int(choice[0])]), "colour2": _colour(_SA_CUBES[int(choice[1])])}

  def nouns(self):
    return ("cube",)

  def named_objects(self, choice):
    return (_SA_CUBES[int(choice[0])], _SA_CUBES[int(choice[1])])

  def _success(self, s, choice):
    ok = jnp.stack([jnp.stack([s.on(s.i(a), s.i(b)) & s.on_table(s.i(b)) & s.resting(s.i(a)) if a != b
                               else jnp.asarray(False) for b in _SA_CUBES]) for a in _SA_CUBES])
    return ok[choice[0], choice[1]]

  def _success_state(self, scene, qpos, choice):
    return _put_on(scene, qpos, _SA_CUBES[int(choice[0])], _SA_CUBES[int(choice[1])])


@dataclasses.dataclass(frozen=True)
class PickBread(Task):
  """No choices."""

  def _layout(self, key, st, choice):
    return _single_arm_layout(key, st)

  def nouns(self):
    return ("bread",)

  def named_objects(self, choice):
    return ("bread",)

  def _success(self, s, choice):
    return s.held_by(s.i("bread"), 0)

  def _success_state(self, scene, qpos, choice):
    return _lift_held(scene, qpos, "bread", 0)


# ---- bimanual (aloha, arx) ----------------------------------------------------------------------------------

_BI_CUBES = ("cube_red", "cube_blue")
_BI_PLATES = ("plate_left", "plate_right")  # by side


def _bimanual_layout(key, st, cube_side: jax.Array) -> jax.Array:
  """``cube_side``: traced 0/1, the side (0 left) of the first cube; the other cube goes opposite."""
  k_swap, k_place = jax.random.split(key)
  b = _LayoutBuilder(st)
  tray_back = jax.random.bernoulli(k_swap).astype(jnp.int32)
  front, back = b.region("centre_front"), b.region("centre_back")
  b.on_table("tray", _select(tray_back, [front, back]), yaw=(-0.1, 0.1))
  b.on_table("box", _select(1 - tray_back, [front, back]), yaw=(-0.15, 0.15))
  b.on_table("plate_left", "left_plate", yaw=_PLATE_YAW)
  b.on_table("plate_right", "right_plate", yaw=_PLATE_YAW)
  sides = [b.region("left"), b.region("right")]
  b.on_table(_BI_CUBES[0], _select(cube_side, sides))
  b.on_table(_BI_CUBES[1], _select(1 - cube_side, sides))
  return b.sample(k_place, ("tray", "box") + _BI_PLATES + _BI_CUBES)


def _cube_side(choice_cube: jax.Array, side: jax.Array) -> jax.Array:
  """Side of cube 0 such that cube ``choice_cube`` ends up on ``side``."""
  return jnp.where(choice_cube == 0, side, 1 - side).astype(jnp.int32)


@dataclasses.dataclass(frozen=True)
class HandoverBlock(Task):
  """choice ``[cube]``; the block starts on the left; success: held by the right gripper only."""

  def _choice(self, key):
    return jnp.array([jax.random.randint(key, (), 0, len(_BI_CUBES)), 0], jnp.int32)

  def _layout(self, key, st, choice):
    return _bimanual_layout(key, st, _cube_side(choice[0], jnp.int32(0)))

  def words(self, choice):
    return {"colour": _colour(_BI_CUBES[int(choice[0])])}

  def nouns(self):
    return ("block",)

  def named_objects(self, choice):
    return (_BI_CUBES[int(choice[0])],)

  def _success(self, s, choice):
    ok = jnp.stack([s.held_by(s.i(c), 1) & s.released_by(s.i(c), 0) for c in _BI_CUBES])
    return ok[choice[0]]

  def _success_state(self, scene, qpos, choice):
    return _lift_held(scene, qpos, _BI_CUBES[int(choice[0])], 1)


@dataclasses.dataclass(frozen=True)
class LiftTray(Task):
  """No choices; success: the tray lifted, level, each gripper at the handle on its side."""

  def _choice(self, key):
    return jnp.array([jax.random.randint(key, (), 0, 2), 0], jnp.int32)  # slot 0: side of the red cube

  def _layout(self, key, st, choice):
    return _bimanual_layout(key, st, choice[0])

  def nouns(self):
    return ("tray",)

  def named_objects(self, choice):
    return ("tray",)

  def _success(self, s, choice):
    t = s.i("tray")
    return (s.lifted(t) & s.level(t) & s.near_grasp(s.handle(t, 0), 0, HANDLE_DIST_M)
            & s.near_grasp(s.handle(t, 1), 1, HANDLE_DIST_M))

  def _success_state(self, scene, qpos, choice):
    st = scene.static
    t = st.object_index("tray")
    p, q = _pose(scene, qpos, "tray")
    p = p + np.array([0.0, 0.0, LIFTED_STATE_M])
    qpos = _set_pose(scene, qpos, "tray", p, q)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, q)
    handles = [p + R.reshape(3, 3) @ np.asarray(st.obj_handles[t, k]) for k in range(2)]
    return _reach(scene, qpos, {0: handles[0], 1: handles[1]})


@dataclasses.dataclass(frozen=True)
class PlaceCubeSidePlate(Task):
  """choice ``[cube, side]``; the cube starts on that side; success: on that side's plate.

  That the arm on that side did it is what the instruction asks; the state
  check cannot see which arm moved the cube.
  """

  def _choice(self, key):
    k1, k2 = jax.random.split(key)
    return jnp.array([jax.random.randint(k1, (), 0, len(_BI_CUBES)), jax.random.randint(k2, (), 0, 2)], jnp.int32)

  def _layout(self, key, st, choice):
    return _bimanual_layout(key, st, _cube_side(choice[0], choice[1]))

  def words(self, choice):
    return {"colour": _colour(_BI_CUBES[int(choice[0])]), "side": SIDES[int(choice[1])]}

  def nouns(self):
    return ("cube", "plate")

  def named_objects(self, choice):
    return (_BI_CUBES[int(choice[0])], _BI_PLATES[int(choice[1])])

  def _success(self, s, choice):
    return _cube_on_plate(s, _BI_CUBES, _BI_PLATES, choice)

  def _success_state(self, scene, qpos, choice):
    return _put_on(scene, qpos, _BI_CUBES[int(choice[0])], _BI_PLATES[int(choice[1])])


@dataclasses.dataclass(frozen=True)
class CubesInBox(Task):
  """No choices (slot 0: side of the red cube); success: both cubes inside the box."""

  def _choice(self, key):
    return jnp.array([jax.random.randint(key, (), 0, 2), 0], jnp.int32)

  def _layout(self, key, st, choice):
    return _bimanual_layout(key, st, choice[0])

  def nouns(self):
    return ("cubes", "box")

  def named_objects(self, choice):
    return _BI_CUBES + ("box",)

  def _success(self, s, choice):
    return jnp.all(jnp.stack([s.inside(s.i(c), s.i("box")) & s.resting(s.i(c)) for c in _BI_CUBES]))

  def _success_state(self, scene, qpos, choice):
    qpos = _put_on(scene, qpos, _BI_CUBES[0], "box", (-0.04, 0.0))
    return _put_on(scene, qpos, _BI_CUBES[1], "box", (0.04, 0.0))


# ---- humanoid (gr1) -------------------------------------------------------------------------------------------

_HU_OBJECTS = ("bread", "carton")
_HU_WORDS = {"bread": "bread", "carton": "milk carton"}
_BREAD_YAW = (-0.2, 0.2)  # long axis along x: the hands (palms facing +-y) close across it


# GR1's hands reach across to about y = +-0.05 only (shoulder-roll limits; palms facing each
# other): an object the hand on the plate's side takes off the tray must lie on that half of it.
_HU_TRAY_SHIFT_M = 0.09  # tray_to_plate: the tray's centre this far towards the plate (world y)
_HU_TRAY_BACK_M = 0.04  # tray_to_plate: and this far back towards the robot (world -x)
_HU_PLATE_SHIFT_M = 0.055  # tray_to_plate: the plate this far further out (clear of the shifted tray)
_HU_ON_TRAY_X_M = (-0.01, 0.01)  # tray_to_plate: the object's centre along the tray's body x, towards the plate


# handover_object: the tray this far back (world +x), clear of the midline spot (its front edge at
# x ~0.20: the loaf, turned ~50 deg in the giver's hand, is set down at x = 0.115 and reaches to ~0.17).
_HU_HANDOVER_TRAY_BACK_M = 0.13
_HU_HANDOVER_OTHER_Y_M = (0.15, 0.2)  # handover_object: |y| of the object not handed over (receiver's side)


_HU_BOX_BACK_M = 0.03  # object_in_box: the box this far back (world +x), clear of the front row


def _humanoid_layout(key, st, plate_side: jax.Array, obj0_side: jax.Array,
                     on_tray: jax.Array | None = None, handover: jax.Array | None = None,
                     box_along_x: bool = False) -> jax.Array:
  """Tray in the middle; plate on ``plate_side`` (0 left), box opposite; the two objects in
  the front row, the first (bread) on ``obj0_side``, except object ``on_tray`` (if given),
  which starts on the tray: then the tray is :data:`_HU_TRAY_SHIFT_M` towards the plate and
  the object lies on the tray's plate half with its long axis along world x (the way the
  bread lies in the front row), within reach of the hand on the plate's side. With
  ``handover`` (the object handed over, traced), the middle of the table in front of the tray
  is kept clear for the set-down: the tray :data:`_HU_HANDOVER_TRAY_BACK_M` further back, the
  other object at the far end of its side's front row. ``box_along_x`` (static): the box's long
  side along world x (the way the loaf lies: it fits in along it with 2.5 cm to spare at each end,
  across it only 0.5 cm), :data:`_HU_BOX_BACK_M` further back."""
  b = _LayoutBuilder(st)
  sides = [b.region("left"), b.region("right")]
  plate_region = _select(plate_side, sides)
  if on_tray is None:
    lo, hi = b.region("centre")
    back = jnp.array([_HU_HANDOVER_TRAY_BACK_M if handover is not None else 0.0, 0.0], jnp.float32)
    b.on_table("tray", (lo + back, hi + back), yaw=(np.pi / 2 - 0.05, np.pi / 2 + 0.05))
  else:
    lo, hi = b.region("centre")
    toward_y = jnp.where(plate_side == 0, 1.0, -1.0) * jnp.array([0.0, 1.0], jnp.float32)
    shift = _HU_TRAY_SHIFT_M * toward_y - jnp.array([_HU_TRAY_BACK_M, 0.0], jnp.float32)
    b.on_table("tray", (lo + shift, hi + shift), yaw=(np.pi / 2 - 0.05, np.pi / 2 + 0.05))
    plate_region = tuple(r + _HU_PLATE_SHIFT_M * toward_y for r in plate_region)
  b.on_table("plate", plate_region, yaw=_PLATE_YAW)
  if box_along_x:
    back = jnp.array([_HU_BOX_BACK_M, 0.0], jnp.float32)
    box_lo, box_hi = _select(1 - plate_side, sides)
    b.on_table("box", (box_lo + back, box_hi + back), yaw=(-0.1, 0.1))
  else:
    b.on_table("box", _select(1 - plate_side, sides), yaw=(np.pi / 2 - 0.1, np.pi / 2 + 0.1))
  front = [b.region("front_left"), b.region("front_right")]
  if handover is None:
    b.on_table("bread", _select(obj0_side, front), yaw=_BREAD_YAW)
    b.on_table("carton", _select(1 - obj0_side, front))
  else:
    (xl, _), (xh, _) = b.region("front_left")
    y0, y1 = _HU_HANDOVER_OTHER_Y_M
    far = [(jnp.array([xl, y0], jnp.float32), jnp.array([xh, y1], jnp.float32)),
           (jnp.array([xl, -y1], jnp.float32), jnp.array([xh, -y0], jnp.float32))]
    for k, (obj, side) in enumerate((("bread", obj0_side), ("carton", 1 - obj0_side))):
      near_lo, near_hi = _select(side, front)
      far_lo, far_hi = _select(side, far)
      given = handover == k
      kw = {"yaw": _BREAD_YAW} if obj == "bread" else {}
      b.on_table(obj, (jnp.where(given, near_lo, far_lo), jnp.where(given, near_hi, far_hi)), **kw)
  support = None
  if on_tray is not None:
    # The chosen object rests on the tray instead, turned -90 deg to it (the tray lies across,
    # yaw ~pi/2: the object's long axis then runs along world x), on the plate's half of it
    # (the tray's body +x is world +y, the left).
    tray = st.object_index("tray")
    inner = np.asarray(st.obj_inner_half[tray])
    toward = jnp.where(plate_side == 0, 1.0, -1.0)
    support = {}
    for obj in _HU_OBJECTS:
      i = st.object_index(obj)
      room_y = max(float(inner[1] - st.obj_half[i, 0]) - 0.003, 0.0)  # the object's x along the tray's y
      x0, x1 = toward * _HU_ON_TRAY_X_M[0], toward * _HU_ON_TRAY_X_M[1]
      support[i] = (jnp.stack([jnp.minimum(x0, x1), jnp.asarray(-room_y, jnp.float32)]),
                    jnp.stack([jnp.maximum(x0, x1), jnp.asarray(room_y, jnp.float32)]),
                    (-np.pi / 2 - 0.05, -np.pi / 2 + 0.05))
  return b.sample(key, ("tray", "plate", "box") + _HU_OBJECTS, tray_choice=(on_tray, support))


@dataclasses.dataclass(frozen=True)
class TrayToPlate(Task):
  """choice ``[object, plate side]``; the hand on the plate's side does it."""

  def _choice(self, key):
    k1, k2 = jax.random.split(key)
    return jnp.array([jax.random.randint(k1, (), 0, 2), jax.random.randint(k2, (), 0, 2)], jnp.int32)

  def _layout(self, key, st, choice):
    # The object left in the front row lies on the far side from the plate, clear of the tray.
    _, k = jax.random.split(key)
    front_side = jnp.where(choice[0] == 0, choice[1], 1 - choice[1])  # the bread's side: the other object's
    return _humanoid_layout(k, st, choice[1], front_side.astype(jnp.int32), on_tray=choice[0])

  def words(self, choice):
    return {"object": _HU_WORDS[_HU_OBJECTS[int(choice[0])]]}

  def nouns(self):
    return ("tray", "plate")

  def named_objects(self, choice):
    return (_HU_OBJECTS[int(choice[0])], "plate")

  def _success(self, s, choice):
    ok = jnp.stack([s.on(s.i(o), s.i("plate")) & s.resting(s.i(o)) for o in _HU_OBJECTS])
    return ok[choice[0]]

  def _success_state(self, scene, qpos, choice):
    return _put_on(scene, qpos, _HU_OBJECTS[int(choice[0])], "plate")


def _front_choice(key):
  k1, k2 = jax.random.split(key)
  return jnp.array([jax.random.randint(k1, (), 0, 2), jax.random.randint(k2, (), 0, 2)], jnp.int32)


def _obj0_side(choice):
  """Side of the bread such that object ``choice[0]`` is on side ``choice[1]``."""
  return _cube_side(choice[0], choice[1])


def _hand_of_side(scene, qpos, obj):
  """The manipulator (0 left, 1 right) on the object's side of the body (+y is left)."""
  p, _ = _pose(scene, qpos, obj)
  base = scene.model.site(scene.robot_prefix + embodiments.get(scene.embodiment).base_site)
  d = mujoco.MjData(scene.model)
  d.qpos[:] = qpos
  mujoco.mj_kinematics(scene.model, d)
  return 0 if p[1] >= d.site_xpos[base.id][1] else 1


@dataclasses.dataclass(frozen=True)
class LiftObject(Task):
  """choice ``[object, side it starts on]``; success: held by either hand."""

  def _choice(self, key):
    return _front_choice(key)

  def _layout(self, key, st, choice):
    k_plate, k = jax.random.split(key)
    return _humanoid_layout(k, st, jax.random.randint(k_plate, (), 0, 2), _obj0_side(choice))

  def words(self, choice):
    return {"object": _HU_WORDS[_HU_OBJECTS[int(choice[0])]]}

  def named_objects(self, choice):
    return (_HU_OBJECTS[int(choice[0])],)

  def _success(self, s, choice):
    ok = jnp.stack([s.held_by(s.i(o), 0) | s.held_by(s.i(o), 1) for o in _HU_OBJECTS])
    return ok[choice[0]]

  def _success_state(self, scene, qpos, choice):
    obj = _HU_OBJECTS[int(choice[0])]
    return _lift_held(scene, qpos, obj, _hand_of_side(scene, qpos, obj))


@dataclasses.dataclass(frozen=True)
class ObjectInBox(Task):
  """choice ``[object, side it starts on]``; the box is on that side too."""

  def _choice(self, key):
    return _front_choice(key)

  def _layout(self, key, st, choice):
    # The box on the object's side (the plate opposite): one hand reaches both.
    _, k = jax.random.split(key)
    return _humanoid_layout(k, st, 1 - choice[1], _obj0_side(choice), box_along_x=True)

  def words(self, choice):
    return {"object": _HU_WORDS[_HU_OBJECTS[int(choice[0])]]}

  def nouns(self):
    return ("box",)

  def named_objects(self, choice):
    return (_HU_OBJECTS[int(choice[0])], "box")

  def _success(self, s, choice):
    ok = jnp.stack([s.inside(s.i(o), s.i("box")) & s.resting(s.i(o)) for o in _HU_OBJECTS])
    return ok[choice[0]]

  def _success_state(self, scene, qpos, choice):
    return _put_on(scene, qpos, _HU_OBJECTS[int(choice[0])], "box")


@dataclasses.dataclass(frozen=True)
class HandoverObject(Task):
  """choice ``[object, giving side]``; the object starts on the giver's side; success:
  held by the other hand, released by the giver."""

  def _choice(self, key):
    return _front_choice(key)

  def _layout(self, key, st, choice):
    k_plate, k = jax.random.split(key)
    return _humanoid_layout(k, st, jax.random.randint(k_plate, (), 0, 2), _obj0_side(choice), handover=choice[0])

  def words(self, choice):
    side = SIDES[int(choice[1])]
    return {"object": _HU_WORDS[_HU_OBJECTS[int(choice[0])]], "side": side, "other": OTHER_SIDE[side]}

  def nouns(self):
    return ("hand",)

  def named_objects(self, choice):
    return (_HU_OBJECTS[int(choice[0])],)

  def _success(self, s, choice):
    ok = jnp.stack([jnp.stack([s.held_by(s.i(o), 1 - g) & s.released_by(s.i(o), g) for g in (0, 1)])
                    for o in _HU_OBJECTS])
    return ok[choice[0], choice[1]]

  def _success_state(self, scene, qpos, choice):
    return _lift_held(scene, qpos, _HU_OBJECTS[int(choice[0])], 1 - int(choice[1]))


# ---- registry -------------------------------------------------------------------------------------------------

_SA_DEMOS = ("panda", "human_hand")

_ALL_TASKS: tuple[Task, ...] = (
    PickCube(
        "pick_cube", "single_arm", "pick up the {colour} cube",
        ("pick up the {colour} cube", "lift the {colour} cube off the table", "grab the {colour} cube and raise it",
         "take the {colour} cube and lift it up", "pick the {colour} cube up"),
        ("could you raise the {colour} cube from the table", "get the {colour} cube up into the air",
         "hoist the {colour} cube"), _SA_DEMOS),
    PlaceCubeOnPlate(
        "place_cube_on_plate", "single_arm", "put the {colour} cube on the {plate_colour} plate",
        ("put the {colour} cube on the {plate_colour} plate", "place the {colour} cube onto the {plate_colour} plate",
         "move the {colour} cube to the {plate_colour} plate", "set the {colour} cube down on the {plate_colour} plate",
         "pick up the {colour} cube and put it on the {plate_colour} plate"),
        ("the {colour} cube belongs on the {plate_colour} plate",
         "transfer the {colour} cube over to the {plate_colour} plate",
         "drop the {colour} cube onto the {plate_colour} plate"), _SA_DEMOS),
    PushCube(
        "push_cube", "single_arm", "push the {colour} cube to the {side}",
        ("push the {colour} cube to the {side}", "slide the {colour} cube to the {side}",
         "shove the {colour} cube over to the {side} side", "nudge the {colour} cube toward the {side}",
         "move the {colour} cube to the {side} by pushing it"),
        ("push the {colour} cube over to the {side} side of the table",
         "the {colour} cube needs to go {side}, push it there", "sweep the {colour} cube to your {side}"), _SA_DEMOS),
    StackCubes(
        "stack_cubes", "single_arm", "stack the {colour} cube on the {colour2} cube",
        ("stack the {colour} cube on the {colour2} cube", "put the {colour} cube on top of the {colour2} cube",
         "place the {colour} cube onto the {colour2} cube",
         "pick up the {colour} cube and stack it on the {colour2} cube", "set the {colour} cube on the {colour2} cube"),
        ("build a tower with the {colour} cube over the {colour2} cube",
         "the {colour} cube goes on top of the {colour2} cube", "rest the {colour} cube on the {colour2} cube"),
        _SA_DEMOS),
    PickBread(
        "pick_bread", "single_arm", "pick up the bread",
        ("pick up the bread", "lift the bread off the table", "grab the bread", "take the bread and lift it",
         "pick the bread up"),
        ("raise the loaf of bread", "get the bread up off the table", "hold the bread up in the air"),
        ("human_hand",)),
    HandoverBlock(
        "handover_block", "bimanual", "hand the {colour} block from the left arm to the right arm",
        ("hand the {colour} block from the left arm to the right arm",
         "pass the {colour} block from the left gripper to the right gripper",
         "pick up the {colour} block with the left arm and give it to the right arm",
         "transfer the {colour} block from left to right", "hand over the {colour} block to the right arm"),
        ("move the {colour} block across, left gripper to right gripper",
         "the left arm should give the {colour} block to the right arm",
         "swap the {colour} block over from the left gripper into the right one"), ("aloha",)),
    LiftTray(
        "lift_tray", "bimanual", "lift the tray with both arms",
        ("lift the tray with both arms", "raise the tray using both grippers", "pick up the tray with two arms",
         "grab both handles of the tray and lift it", "use both arms to lift the tray"),
        ("hold the tray up with both grippers", "carry the tray up off the table with both arms",
         "both arms together: lift the tray"), ("aloha",)),
    PlaceCubeSidePlate(
        "place_cube_side_plate", "bimanual", "place the {colour} cube on the {side} plate with the {side} arm",
        ("place the {colour} cube on the {side} plate with the {side} arm",
         "use the {side} arm to put the {colour} cube on the {side} plate",
         "with the {side} gripper, move the {colour} cube onto the {side} plate",
         "put the {colour} cube on the {side} plate using the {side} arm",
         "the {side} arm places the {colour} cube on the {side} plate"),
        ("set the {colour} cube onto the plate on the {side}, using the arm on that side",
         "grab the {colour} cube with the {side} arm and drop it on the {side} plate",
         "{side} arm: {colour} cube to the {side} plate"), ("aloha",)),
    CubesInBox(
        "cubes_in_box", "bimanual", "put both cubes in the box",
        ("put both cubes in the box", "place the two cubes into the box", "drop both cubes inside the box",
         "move both cubes into the box", "put the red and the blue cubes in the box"),
        ("pack both cubes into the box", "the two cubes go in the box", "get both cubes inside the box"),
        ("aloha",)),
    TrayToPlate(
        "tray_to_plate", "humanoid", "take the {object} from the tray and place it on the plate",
        ("take the {object} from the tray and place it on the plate", "move the {object} from the tray to the plate",
         "pick the {object} off the tray and put it on the plate",
         "transfer the {object} from the tray onto the plate", "lift the {object} from the tray and set it on the plate"),
        ("the {object} should go from the tray to the plate",
         "grab the {object} on the tray and drop it onto the plate",
         "relocate the {object} from the tray to the plate"), ("gr1",)),
    LiftObject(
        "lift_object", "humanoid", "lift the {object}",
        ("lift the {object}", "pick up the {object}", "raise the {object} off the table", "grab the {object} and lift it",
         "hold the {object} up"),
        ("get the {object} up into the air", "take hold of the {object} and raise it", "the {object}: lift it up"),
        ("gr1",)),
    ObjectInBox(
        "object_in_box", "humanoid", "place the {object} in the box",
        ("place the {object} in the box", "put the {object} into the box", "drop the {object} inside the box",
         "move the {object} into the box", "pick up the {object} and put it in the box"),
        ("the {object} goes in the box", "pack the {object} into the box", "stow the {object} in the box"), ("gr1",)),
    HandoverObject(
        "handover_object", "humanoid", "hand the {object} from the {side} hand to the {other} hand",
        ("hand the {object} from the {side} hand to the {other} hand",
         "pass the {object} from your {side} hand to your {other} hand",
         "pick up the {object} with the {side} hand and give it to the {other} hand",
         "transfer the {object} from the {side} hand to the {other} hand",
         "move the {object} over from the {side} hand into the {other} hand"),
        ("swap the {object} into the {other} hand, starting with the {side} hand",
         "the {side} hand should give the {object} to the {other} hand",
         "{side} hand to {other} hand: the {object}"), ("gr1",)),
)
_TASKS = {t.name: t for t in _ALL_TASKS}


def names() -> tuple[str, ...]:
  """Every task name, in definition order."""
  return tuple(_TASKS)


def get_task(name: str) -> Task:
  """The task called ``name``; unknown names raise ``KeyError`` listing the known ones."""
  try:
    return _TASKS[name]
  except KeyError:
    raise KeyError(f"unknown task {name!r}; known: {', '.join(_TASKS)}") from None


def tasks_for(embodiment: str) -> tuple[Task, ...]:
  """The tasks an embodiment's scene can run (evaluation included), in definition order."""
  family = embodiments.get(embodiment).family
  task_family = _EMBODIMENT_TASK_FAMILY[family]
  return tuple(t for t in _ALL_TASKS if t.family == task_family)


def demo_tasks_for(embodiment: str) -> tuple[Task, ...]:
  """The tasks an embodiment has demonstrations of (e.g. the bread pickup: human hand only)."""
  return tuple(t for t in tasks_for(embodiment) if embodiment in t.demo_embodiments)
