"""The evaluation reset on the device: a batch of episodes' starts in one jitted, vmapped call per env.

An episode is fixed by its :class:`EpisodeSpec` row: its seed (the task's
layout and choices, the moving camera's path), and its perturbation's seed,
family and severity. :func:`reset` maps a batch of rows to

* the task's parameters, ``qpos (nq,)`` and ``ctrl (nu,)``: the layout from
  :meth:`Env.initial <ucag_jax.sim.envs.Env.initial>`, the robot at home or,
  for ``robot``, with joint noise (:func:`perturb.perturb_init_state`) and its
  actuator targets on the new pose; for ``layout``, the objects spread and the
  parked distractors (:func:`perturb.distractor_mask`, an array) brought in;
* the :class:`EvalSetup` of every episode: view 0's camera change
  (``camera``), its intrinsics, the lights (``light``), the render colours
  (``background``), the paraphrase-0 instruction bytes, and the post-render
  key (``noise``, the ``background`` pattern);
* on the MJX backend the initial ``mjx.Data`` too (the same call); the C
  backend starts ``mujoco`` from the same arrays, so the same seeds give the
  same qpos, ctrl, params, cam_path and setup on both.

Every family is computed for every episode and the episode's own kept
(``jnp.where``): family and severity are per-episode data, a batch may mix
them, and what a family does not change stays bit for bit what it was.

Once per env (:func:`for_env`): view 0's home pose and intrinsics, the scene
facts the families need, the instruction table (the task's paraphrase-0 text
for every choice case, :data:`CHOICE_VALUES` values per choice slot, as bytes
the call gathers from) and the jitted function: one compile per env and batch
size, none on a second call.

Host side, per batch: the keys from the seeds (NumPy, no JAX dispatch) and
the B instruction strings (a list lookup by choice case). Strings stay on the
host where they must: the ``language`` family's perturbed text
(:func:`perturb.perturb_instruction` draws with Python's ``random`` from the
episode's perturbation seed) and explicitly given ``instructions`` are built
per episode there (a few µs each, bytes encoded once per distinct string).

Shapes: B episodes, nq/nu model sizes, N objects, G geoms, L lights,
T = :data:`~ucag_jax.data.schema.TEXT_BYTES` text bytes.
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from ucag_jax import _pytree
from ucag_jax import geometry
from ucag_jax.data import schema
from ucag_jax.sim import perturb as perturb_lib
from ucag_jax.sim import render
from ucag_jax.sim import tasks as tasks_lib

#: Values per task-choice slot that the instruction table covers (every registered task uses 0..1).
CHOICE_VALUES = 4
_NONE = perturb_lib.FAMILIES.index("noise")  # "no perturbation" is noise at severity 0 (its post-render key)
_F = {name: i for i, name in enumerate(perturb_lib.FAMILIES)}


@_pytree.dataclass
class EvalSetup:
  """What a perturbation changes in one episode's observations (a leading B when batched).

  Attributes:
    cam_delta: ``(4, 4)`` ``T_cam_cam'`` applied to view 0's pose every step.
    K0: ``(3, 3)`` view 0's intrinsics.
    lights: :class:`render.Lights` of the episode.
    geom_rgba: ``(G, 4)`` render colours (background family).
    text: ``(T,)`` uint8 instruction bytes; text_mask ``(T,)`` bool.
    post_key: ``(2,)`` PRNG key of the post-render family.
  """

  cam_delta: jax.Array
  K0: jax.Array
  lights: Any
  geom_rgba: jax.Array
  text: jax.Array
  text_mask: jax.Array
  post_key: jax.Array


def scene_info(env) -> perturb_lib.SceneInfo:
  """The :class:`perturb.SceneInfo` of an env's scene (background, region, objects, limits)."""
  sc = env.scene
  lo, hi = sc.regions.get("workspace", sc.table_xy)
  return perturb_lib.SceneInfo(
      background_geom_ids=perturb_lib.geom_ids_by_prefix(env.model, ("floor", "table")) + (-1,),
      region_xy=(float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])),
      rest_z_m=tuple(float(sc.table_top_z + o.rest_z) for o in sc.object_info),
      target_world=(0.0, 0.0, float(sc.table_top_z)),
      q_lo=np.asarray(env.robot.q_lo), q_hi=np.asarray(env.robot.q_hi))


def episode_perturbation(p: perturb_lib.Perturbation | None, seed: int) -> perturb_lib.Perturbation | None:
  """Episode ``seed``'s draw of ``p`` (its own key per episode)."""
  return None if p is None else dataclasses.replace(p, seed=int(p.seed) + int(seed))


# ---- per-episode parameters ----------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class EpisodeSpec:
  """The per-episode parameters of a batch (host NumPy arrays, leading B).

  Attributes:
    seed: ``(B,)`` int64 episode seeds (layout, choices, camera path).
    perturb_seed: ``(B,)`` int64 seeds of the perturbation draws
      (``Perturbation.seed + seed``; the seed itself without a perturbation).
    family: ``(B,)`` int32 indices into :data:`perturb.FAMILIES` (no
      perturbation: ``noise`` at severity 0).
    severity: ``(B,)`` float64 in [0, 1].
    task: ``(B,)`` int32 task indices of a :class:`~ucag_jax.sim.tasks.TaskSwitch`
      env (its ``tasks``), or None for an env of one task.
  """

  seed: np.ndarray
  perturb_seed: np.ndarray
  family: np.ndarray
  severity: np.ndarray
  task: np.ndarray | None = None

  def __post_init__(self):
    n = np.shape(self.seed)
    if len(n) != 1 or not n[0]:
      raise ValueError(f"seeds must be a non-empty (B,) array, got shape {n}")
    for name in ("perturb_seed", "family", "severity") + (() if self.task is None else ("task",)):
      if np.shape(getattr(self, name)) != n:
        raise ValueError(f"{name} must have shape {n} like seed, got {np.shape(getattr(self, name))}")
    fam, sev = np.asarray(self.family), np.asarray(self.severity)
    if np.any((fam < 0) | (fam >= len(perturb_lib.FAMILIES))):
      raise ValueError(f"family indices must be in [0, {len(perturb_lib.FAMILIES)}), got {np.unique(fam)}")
    if not np.all((sev >= 0.0) & (sev <= 1.0)):
      raise ValueError(f"severities must be in [0, 1], got {np.unique(sev)}")
    if self.task is not None and np.any(np.asarray(self.task) < 0):
      raise ValueError(f"task indices must be >= 0, got {np.unique(self.task)}")

  def with_task(self, task_id) -> "EpisodeSpec":
    """The same rows, every one (``task_id`` an int) or each (``(B,)``) on that task of a switch env."""
    return dataclasses.replace(self, task=np.broadcast_to(np.asarray(task_id, np.int32), self.seed.shape).copy())

  @staticmethod
  def concat(specs: Sequence["EpisodeSpec"]) -> "EpisodeSpec":
    """The rows of ``specs`` one after another (all with task indices or none)."""
    with_task = {s.task is not None for s in specs}
    if len(with_task) != 1:
      raise ValueError("concat: either every spec has task indices or none has")
    cat = lambda name: np.concatenate([getattr(s, name) for s in specs])  # noqa: E731
    return EpisodeSpec(cat("seed"), cat("perturb_seed"), cat("family"), cat("severity"),
                       cat("task") if with_task.pop() else None)

  def take(self, rows: np.ndarray) -> "EpisodeSpec":
    """The rows ``rows (B',)`` (indices) of the batch."""
    return EpisodeSpec(*(None if getattr(self, f.name) is None else np.asarray(getattr(self, f.name))[rows]
                         for f in dataclasses.fields(self)))

  @staticmethod
  def of(seeds: Sequence[int], perturbation: perturb_lib.Perturbation | None = None) -> "EpisodeSpec":
    """The rows of ``seeds`` under one perturbation (its seed a base: :func:`episode_perturbation`) or none."""
    seed = np.asarray([int(s) for s in seeds], np.int64)
    if perturbation is None:
      return EpisodeSpec(seed, seed.copy(), np.full(seed.shape, _NONE, np.int32), np.zeros(seed.shape))
    return EpisodeSpec(seed, seed + int(perturbation.seed),
                       np.full(seed.shape, perturb_lib.FAMILIES.index(perturbation.family), np.int32),
                       np.full(seed.shape, float(perturbation.severity)))

  def device_args(self) -> tuple[np.ndarray, ...]:
    """``(keys (B, 2), raw perturbation keys (B, 2), family (B,), severity (B,) float32)`` of the jitted call.

    ``keys`` are ``experts.seed_keys(seed)`` (``PRNGKey`` of the seed as uint32);
    ``fold_in(raw, family)`` is each episode's ``Perturbation.key()``.
    """
    s = self.seed.astype(np.uint32)  # wraps like jnp.asarray(seeds, jnp.uint32)
    keys = np.stack([np.zeros_like(s), s], axis=-1)
    return (keys, perturb_lib.seed_keys(self.perturb_seed), self.family.astype(np.int32),
            self.severity.astype(np.float32))


# ---- once per env ----------------------------------------------------------------------------------
def view0_home(env) -> tuple[np.ndarray, np.ndarray]:
  """View 0's ``T_world_cam (4, 4)`` and ``K (3, 3)`` (float32) with the robot at home (C MuJoCo, host)."""
  m, d = env.model, mujoco.MjData(env.model)
  d.qpos[:] = env.scene.home_qpos
  mujoco.mj_kinematics(m, d)
  mujoco.mj_camlight(m, d)
  c = int(env.camera_ids[0])
  T = render.camera_pose(jnp.asarray(d.cam_xpos[c]), jnp.asarray(d.cam_xmat[c].reshape(3, 3)))
  K = render.camera_intrinsics(env.render_model, c, env.image_size)
  return np.asarray(T), np.asarray(K)


@dataclasses.dataclass(frozen=True)
class InstructionTable:
  """The task's instructions for every choice case (host strings, device bytes).

  Case of a choice vector ``c (C,)`` with every value in ``[0, V)``:
  ``sum_i c_i V^i`` (V = :data:`CHOICE_VALUES`); row ``V^C`` is "out of range".
  A case whose words the task cannot form (an index past its objects) has no
  text (``None``) and is refused when an episode draws it.

  Attributes:
    text: ``(V^C + 1,)`` paraphrase-0 instruction of each case (None: none).
    heldout: the held-out paraphrases of each case (the language family's).
    text_bytes: ``(V^C + 1, T)`` uint8; text_mask ``(V^C + 1, T)`` bool.
    n_slots: C, the task's choice slots (0: the params have no ``choice``).
    n_tasks: 1; or, for the tables of a switch's tasks stacked (:meth:`stack`),
      their number M, every field then ``M (V^C + 1)`` rows, task i's from row
      ``i (V^C + 1)`` on.
  """

  text: tuple[str | None, ...]
  heldout: tuple[tuple[str, ...], ...]
  text_bytes: np.ndarray
  text_mask: np.ndarray
  n_slots: int
  n_tasks: int = 1

  @property
  def rows_per_task(self) -> int:
    return len(self.text) // self.n_tasks

  @staticmethod
  def stack(tables: Sequence["InstructionTable"]) -> "InstructionTable":
    """One table over the tasks of a switch: task i's cases offset by ``i (V^C + 1)`` rows."""
    slots = {t.n_slots for t in tables}
    if len(slots) != 1 or any(t.n_tasks != 1 for t in tables):
      raise ValueError(f"stack: the tables must be of single tasks with equal choice slots, got {sorted(slots)}")
    return InstructionTable(sum((t.text for t in tables), ()), sum((t.heldout for t in tables), ()),
                            np.concatenate([t.text_bytes for t in tables]),
                            np.concatenate([t.text_mask for t in tables]), slots.pop(), len(tables))

  @staticmethod
  def of(task, params_shape) -> "InstructionTable":
    """Every case of ``task`` (``params_shape``: its params' ``jax.eval_shape`` structure)."""
    choice = getattr(params_shape, "choice", None)
    n_slots = 0 if choice is None else int(np.prod(choice.shape))
    template = jax.tree_util.tree_map(lambda s: np.zeros(s.shape, s.dtype), params_shape)
    text, heldout = [], []
    for c in itertools.product(range(CHOICE_VALUES), repeat=n_slots):
      if n_slots:  # case index sum c_i V^i: the first slot varies fastest
        c = c[::-1]
      try:
        p = template.replace(choice=np.asarray(c, choice.dtype).reshape(choice.shape)) if n_slots else template
        text.append(task.instruction(p, 0))
        heldout.append(tuple(task.instructions(p, heldout=True)))
      except (IndexError, KeyError):  # e.g. CUBES[3]: no such object
        text.append(None)
        heldout.append(())
    text.append(None)  # the out-of-range row
    heldout.append(())
    rows = [schema.text_bytes(t or "") for t in text]
    return InstructionTable(tuple(text), tuple(heldout), np.stack([r[0] for r in rows]),
                            np.stack([r[1] for r in rows]), n_slots)

  def case(self, choice: jax.Array, task_id: jax.Array | int = 0) -> jax.Array:
    """``()`` int32 row of one episode's ``choice (C,)`` (pure jnp); ``task_id`` its task in a stacked table."""
    offset = jnp.asarray(task_id, jnp.int32) * self.rows_per_task
    if not self.n_slots:
      return offset
    c = jnp.asarray(choice, jnp.int32).reshape(-1)
    if c.shape != (self.n_slots,):
      raise ValueError(f"choice has {c.shape[0]} slots, the instruction table {self.n_slots}")
    ok = jnp.all((c >= 0) & (c < CHOICE_VALUES))
    idx = jnp.sum(c * jnp.asarray(CHOICE_VALUES ** np.arange(self.n_slots), jnp.int32))
    return (jnp.where(ok, idx, self.rows_per_task - 1) + offset).astype(jnp.int32)

  def check(self, case: np.ndarray, task) -> None:
    """Raise for an episode whose case has no text (a choice the table does not cover)."""
    bad = [int(c) for c in np.unique(case) if self.text[int(c)] is None]
    if bad:
      subs = getattr(task, "tasks", None)
      name = (sorted({subs[c // self.rows_per_task].name for c in bad}) if subs is not None
              else getattr(task, "name", task))
      raise ValueError(
          f"task {name!r} drew choices the instruction table does not cover (cases {bad}; "
          f"the table covers values 0..{CHOICE_VALUES - 1} per choice slot and the words the task can form)")


@dataclasses.dataclass(frozen=True)
class SceneConsts:
  """What the families read from the scene, computed once per env (host NumPy; constants of the jit).

  Attributes:
    T0: ``(4, 4)`` float32 view 0's home ``T_world_cam``; T0_inv its inverse;
      K0 ``(3, 3)`` its intrinsics.
    delta_home: ``(4, 4)`` float32 ``T0_inv @ T0`` as the host loop rounded it
      (the ``cam_delta`` of every episode the camera family leaves alone).
    info: the :class:`perturb.SceneInfo`.
    background_ids: ``(Gb,)`` int32; rest_z: ``(N,)`` float32.
    slot_qpos_adr: ``(80,)`` int; command_mask ``(80,)`` bool.
  """

  T0: np.ndarray
  T0_inv: np.ndarray
  K0: np.ndarray
  delta_home: np.ndarray
  info: perturb_lib.SceneInfo
  background_ids: np.ndarray
  rest_z: np.ndarray
  slot_qpos_adr: np.ndarray
  command_mask: np.ndarray

  @staticmethod
  def of(env) -> "SceneConsts":
    T0, K0 = view0_home(env)
    T0_inv = np.asarray(geometry.se3_inverse(jnp.asarray(T0)))
    info = scene_info(env)
    return SceneConsts(T0=T0, T0_inv=T0_inv, K0=K0,
                       delta_home=(T0_inv @ np.asarray(T0, np.float64)).astype(np.float32), info=info,
                       background_ids=np.asarray(info.background_geom_ids, np.int32),
                       rest_z=np.asarray(info.rest_z_m, np.float32),
                       slot_qpos_adr=np.asarray(env.robot.slot_qpos_adr),
                       command_mask=np.asarray(env.robot.command_mask, bool))


# ---- one episode (pure) ----------------------------------------------------------------------------
def episode_start(env, sc: SceneConsts, table: InstructionTable, key, raw_pkey, family, severity, task_id=None):
  """One episode's start (pure jnp; vmap it).

  Args:
    env: the :class:`~ucag_jax.sim.envs.Env` (static).
    sc, table: the env's :class:`SceneConsts` and :class:`InstructionTable` (static).
    key: ``(2,)`` the episode's key (``experts.seed_keys`` of its seed).
    raw_pkey: ``(2,)`` ``PRNGKey`` of its perturbation seed.
    family: ``()`` int32 index into :data:`perturb.FAMILIES`; severity ``()`` float32.
    task_id: ``()`` int32 the episode's task of a :class:`~ucag_jax.sim.tasks.TaskSwitch` env; None
      for an env of one task.

  Returns:
    ``(params, qpos (nq,), ctrl (nu,) float32, cam_path (10,), setup, case ())``.
  """
  pkey = jax.random.fold_in(raw_pkey, family)  # = Perturbation(family, severity, seed).key()
  s = severity
  params, qpos, cam_path = env.initial(key, task_id)
  home_ctrl = jnp.asarray(env.scene.home_ctrl, jnp.float32)
  info = sc.info

  # robot: joint noise on the command slots; the actuators hold the new pose.
  cmask = sc.command_mask
  used = np.flatnonzero(cmask)
  state_80 = jnp.where(cmask, qpos[sc.slot_qpos_adr], 0.0)
  s80 = perturb_lib.perturb_init_state(pkey, state_80, jnp.asarray(cmask), s, info.q_lo, info.q_hi)
  robot = family == _F["robot"]
  qpos = jnp.where(robot, qpos.at[sc.slot_qpos_adr[used]].set(s80[used]), qpos)
  ctrl = jnp.where(robot, env.targets(home_ctrl, s80, jnp.asarray(cmask)), home_ctrl)

  # layout: the task objects spread, parked distractors brought onto the table.
  obj = params.object_qpos
  moved = perturb_lib.perturb_layout(pkey, obj, info.region_xy, s, perturb_lib.distractor_mask(obj, info.region_xy),
                                     jnp.asarray(sc.rest_z, obj.dtype), info.min_dist_m)
  obj = jnp.where(family == _F["layout"], moved, obj)
  for i, a in enumerate(env.static.object_qpos_adr):
    qpos = qpos.at[a:a + 7].set(obj[i])
  params = params.replace(object_qpos=obj)

  # camera: view 0 shifted, turned, zoomed (the delta the observation applies to its pose).
  T0, K0 = jnp.asarray(sc.T0), jnp.asarray(sc.K0)
  T, K = perturb_lib.perturb_camera(pkey, T0, K0, s, target_world=jnp.asarray(info.target_world, T0.dtype))
  camera = family == _F["camera"]
  cam_delta = jnp.where(camera, jnp.asarray(sc.T0_inv) @ T, jnp.asarray(sc.delta_home))
  K0 = jnp.where(camera, K, K0)

  # light and background colours.
  base = env.render_config.lights
  lit = perturb_lib.perturb_lights(pkey, base, s)
  lights = jax.tree_util.tree_map(lambda a, b: jnp.where(family == _F["light"], a, b), lit, base)
  rm = env.render_model
  k_colour, _ = jax.random.split(pkey)
  rgba = perturb_lib.perturb_background(k_colour, rm, sc.background_ids, s).geom_rgba
  geom_rgba = jnp.where(family == _F["background"], rgba, rm.geom_rgba)

  case = table.case(getattr(params, "choice", jnp.zeros((0,), jnp.int32)), 0 if task_id is None else task_id)
  setup = EvalSetup(cam_delta=cam_delta.astype(jnp.float32), K0=K0.astype(jnp.float32), lights=lights,
                    geom_rgba=geom_rgba.astype(jnp.float32), text=jnp.asarray(table.text_bytes)[case],
                    text_mask=jnp.asarray(table.text_mask)[case], post_key=pkey)
  return params, qpos, ctrl, cam_path, setup, case


# ---- the batched call ------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class DeviceReset:
  """An env's reset tables and its jitted batched call (:func:`for_env`).

  ``fn(keys, raw_pkeys, family, severity)`` (:meth:`EpisodeSpec.device_args`;
  on a :class:`~ucag_jax.sim.tasks.TaskSwitch` env a fifth argument, the
  ``(B,)`` int32 task indices) returns ``(start, setup, case (B,))`` where ``start`` is the batched
  ``EnvState`` on the MJX backend and ``(params, qpos, ctrl, cam_path)`` on
  the C backend. ``batched`` is the same function un-jitted (pure; call it
  inside another jit, e.g. an episode's: ``fn`` carries compiler options,
  which JAX refuses on a nested jit).
  """

  consts: SceneConsts
  table: InstructionTable
  fn: Any
  batched: Any


def for_env(env) -> DeviceReset:
  """The env's :class:`DeviceReset`, built on the first call and cached on the env."""
  return env.cached(("eval_device_reset",), lambda: _build(env))


def _build(env) -> DeviceReset:
  sc = SceneConsts.of(env)
  if isinstance(env.task, tasks_lib.TaskSwitch):  # one table per task, stacked: rows offset by the task
    table = InstructionTable.stack([_table(t, lambda k, t=t: t.sample(k, env.scene)) for t in env.task.tasks])
  else:
    table = _table(env.task, env.initial)

  def one(key, raw_pkey, family, severity, task_id=None):
    params, qpos, ctrl, cam_path, setup, case = episode_start(env, sc, table, key, raw_pkey, family, severity,
                                                              task_id)
    if env.backend == "mjx":
      return env.reset_from_one(params, qpos, cam_path, ctrl), setup, case
    return (params, qpos, ctrl, cam_path), setup, case

  # A few ms of small ops at run time; on the CPU LLVM's default -O level costs 2-4x their compile
  # (panda, B = 64: 15.1 -> 7.3 CPU s at level 1, outputs bit for bit the same, run time no slower;
  # experiments/results/bench_reset_cpu.md).
  opts = {"xla_backend_optimization_level": 1} if jax.default_backend() == "cpu" else None
  batched = jax.vmap(one)
  return DeviceReset(sc, table, jax.jit(batched, compiler_options=opts), batched)


def _table(task, sample) -> InstructionTable:
  """A task's :class:`InstructionTable` (``sample(key)``: its params, for a task not of :class:`tasks.Task`)."""
  if isinstance(task, tasks_lib.Task):  # its params: TaskParams, whose choice is all its text depends on
    shape = tasks_lib.TaskParams(object_qpos=jax.ShapeDtypeStruct((0, 7), jnp.float32),
                                 choice=jax.ShapeDtypeStruct((tasks_lib.MAX_CHOICES,), jnp.int32))
  else:
    shape = jax.eval_shape(sample, jax.random.PRNGKey(0))
    shape = shape[0] if isinstance(shape, tuple) else shape
  return InstructionTable.of(task, shape)


def reset(env, spec: EpisodeSpec, instructions: Sequence[str] | None = None):
  """Start the episodes of ``spec`` (module docstring).

  Args:
    env: the :class:`~ucag_jax.sim.envs.Env`.
    spec: the batch's :class:`EpisodeSpec`.
    instructions: ``B`` instruction texts instead of the task's paraphrase 0
      (the language family perturbs them in turn).

  Returns:
    ``(state, setup, texts)``: the batched ``EnvState`` (C: host NumPy arrays;
    MJX: on the device), the :class:`EvalSetup` (leading B, device arrays) and
    the B instruction strings given to the policy.
  """
  B = len(spec.seed)
  if instructions is not None and len(instructions) != B:
    raise ValueError(f"got {len(instructions)} instructions for {B} episodes")
  dr = for_env(env)
  switch = isinstance(env.task, tasks_lib.TaskSwitch)
  if switch != (spec.task is not None):
    raise ValueError("an env over a TaskSwitch needs each episode's task (EpisodeSpec.with_task) and an env of one "
                     f"task takes none; got env task {getattr(env.task, 'name', env.task)!r}, "
                     f"spec.task {'None' if spec.task is None else 'given'}")
  if switch and np.any(spec.task >= len(env.task.tasks)):
    raise ValueError(f"task indices must be < {len(env.task.tasks)} (the switch's tasks {env.task.names}), "
                     f"got {np.unique(spec.task)}")
  start, setup, case = dr.fn(*spec.device_args(), *(() if spec.task is None else (spec.task.astype(np.int32),)))
  case = np.asarray(case)
  lang = spec.family == _F["language"]
  dr.table.check(case if instructions is None else case[lang], env.task)  # the rows that read the table
  setup, texts = _instructions(dr.table, spec, case, setup, instructions)
  if env.backend == "mjx":
    return start, setup, texts
  params, qpos, ctrl, cam_path = start
  # ctrl: home's float64 targets, but where the robot family set them (the jit's float32 values, as before).
  robot = (spec.family == _F["robot"])[:, None]
  ctrl = np.where(robot, np.asarray(ctrl, np.float64), np.asarray(env.scene.home_ctrl, np.float64)[None])
  params = jax.tree_util.tree_map(np.asarray, params)
  state = env.reset_from(params, np.asarray(qpos, np.float64), np.asarray(cam_path, np.float64), ctrl)
  return state, setup, texts


def _instructions(table: InstructionTable, spec: EpisodeSpec, case: np.ndarray, setup: EvalSetup,
                  instructions: Sequence[str] | None):
  """The B strings, and ``setup`` with the bytes of the rows built on the host (language, given texts)."""
  base = list(instructions) if instructions is not None else [table.text[c] for c in case]
  lang = spec.family == _F["language"]
  if not lang.any() and instructions is None:
    return setup, base
  nouns = perturb_lib.SceneInfo().distractor_nouns
  texts = [perturb_lib.perturb_instruction(t, table.heldout[c], float(sv), int(ps), nouns) if is_l else t
           for t, c, sv, ps, is_l in zip(base, case, spec.severity, spec.perturb_seed, lang)]
  rows = np.flatnonzero(lang) if instructions is None else np.arange(len(texts))
  encoded = {t: schema.text_bytes(t) for t in {texts[r] for r in rows}}
  text, mask = np.array(setup.text), np.array(setup.text_mask)
  for r in rows:
    text[r], mask[r] = encoded[texts[r]]
  return setup.replace(text=jnp.asarray(text), text_mask=jnp.asarray(mask)), texts
