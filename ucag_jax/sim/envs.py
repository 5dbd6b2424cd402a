"""Tabletop environments with one API over two physics backends.

``Env(embodiment, task)`` wraps a scene (:mod:`ucag_jax.sim.scenes`) and a task
(:mod:`ucag_jax.sim.tasks`):

* ``reset(keys (B, 2)) -> EnvState`` — a batch of episodes, layouts sampled
  by the task, robot at its home pose (``reset(keys, start_noise_rad=σ)``:
  each arm joint uniform within ±σ of home instead, see :meth:`Env.start_pose`);
  ``reset_from(params, qpos, cam_path, ctrl)`` starts a batch from given
  positions and targets instead (what evaluation's perturbations use);
* ``step(state, command_80 (B, 80), mask_80 (B, 80)) -> EnvState`` — one
  control step at ``CONTROL_HZ`` (20 Hz): active slots become position
  targets of their actuators (inactive slots keep the previous target), then
  ``N_SUBSTEPS`` physics steps;
* ``observe(state) -> Obs`` — K rendered views with view masks, proprio in the
  80-d layout, ``T_base_cam`` and intrinsics per camera, the anchor Jacobian
  and the anchors.

``reset`` and ``step`` mean the same on both backends (``reset_batch`` /
``step_batch`` are the same methods under their older names).

Backends (brax style: one module per engine with the same ``load / init /
step / qpos / poses``, picked from :data:`BACKENDS`). ``"mjx"``: MuJoCo XLA
(:mod:`ucag_jax.sim.physics_mjx`) — the engine on a GPU; ``reset_one`` /
``step_one`` are pure single-environment functions (jit, vmap, ``lax.scan``)
and ``reset`` / ``step`` run their jitted vmaps. ``"c"``: C MuJoCo through
``mujoco.rollout``, threaded over environments (:mod:`ucag_jax.sim.physics_c`)
— the engine on a CPU, where MJX's JAX implementation is orders of magnitude
slower. Both read the same MJCF, task code and renderer (which takes geom
poses). The default is chosen from the JAX default device (GPU/TPU → mjx,
CPU → c), can be forced with ``backend=`` or ``UCAG_SIM_BACKEND``, and is
always reported (``Env.backend``, and in ``repr``).

On a CPU, start Python with ``XLA_FLAGS=--xla_cpu_use_fusion_emitters=false``
(the Makefile and the test suite do): with jaxlib 0.10.x, XLA's CPU fusion
emitters make MJX (and deep FK) compile and run orders of magnitude slower.

Shapes: B environments, K views, S image side, nq/nv/nu model sizes.
"""

from __future__ import annotations

import importlib
import os
from typing import Any, Callable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from ucag_jax import _pytree
from ucag_jax import anchors as anchors_lib
from ucag_jax import embodiments
from ucag_jax import geometry
from ucag_jax import kinematics
from ucag_jax import layout
from ucag_jax import translation
from ucag_jax.sim import render
from ucag_jax.sim import scenes as scenes_lib

#: Backend name -> the module of its physics engine (imported when an Env uses it: MJX is heavy).
BACKENDS: dict[str, str] = {"mjx": "ucag_jax.sim.physics_mjx", "c": "ucag_jax.sim.physics_c"}
CONTROL_HZ = scenes_lib.CONTROL_HZ
N_SUBSTEPS = scenes_lib.N_SUBSTEPS
#: ``fold_in`` tag of the random start pose's key (a stream of its own: the layout keys are unchanged).
_START_POSE_STREAM = 0x57A27


def default_backend() -> str:
  """``UCAG_SIM_BACKEND`` if set, else ``"mjx"`` on GPU/TPU and ``"c"`` on CPU."""
  forced = os.environ.get("UCAG_SIM_BACKEND")
  if forced:
    if forced not in BACKENDS:
      raise ValueError(f"UCAG_SIM_BACKEND={forced!r}; expected one of {tuple(BACKENDS)}")
    return forced
  return "mjx" if jax.default_backend() in ("gpu", "cuda", "rocm", "tpu") else "c"


def physics_module(backend: str):
  """The physics module of a backend name (:data:`BACKENDS`)."""
  if backend not in BACKENDS:
    raise ValueError(f"unknown backend {backend!r}; expected one of {tuple(BACKENDS)}")
  return importlib.import_module(BACKENDS[backend])


@_pytree.dataclass
class EnvState:
  """One environment's state (a leading B axis when batched).

  Attributes:
    physics: MJX: an ``mjx.Data``; C: the ``mjSTATE_FULLPHYSICS`` vector
      ``(nstate,)`` float64.
    qpos: ``(nq,)`` joint positions after the last step.
    ctrl: ``(nu,)`` actuator targets in force.
    task: the task's parameters pytree (layout, choices).
    cam_path: ``(10,)`` parameters of the moving camera's path (zeros if none).
    step: ``()`` int32 control steps taken.
    success: ``()`` bool, the task's success check now.
    ever_success: ``()`` bool, success at any step so far.
  """

  physics: Any
  qpos: jax.Array
  ctrl: jax.Array
  task: Any
  cam_path: jax.Array
  step: jax.Array
  success: jax.Array
  ever_success: jax.Array


@_pytree.dataclass
class Obs:
  """What a policy sees (and the labels the data pipeline stores).

  Attributes:
    rgb: ``(K, S, S, 3)`` uint8; depth_m: ``(K, S, S)`` float32.
    view_mask: ``(K,)`` bool.
    proprio: ``(80,)`` joint positions in the command layout; proprio_mask ``(80,)``.
    T_world_cam, T_base_cam: ``(K, 4, 4)`` OpenCV-convention camera poses.
    K: ``(K, 3, 3)`` intrinsics at image side S.
    J: ``(2, 9, 80)`` anchor Jacobian in the base frame.
    p0_world, p1_world: ``(2, 3)``; R_world ``(2, 3, 3)``; gripper ``(2,)``.
  """

  rgb: jax.Array
  depth_m: jax.Array
  view_mask: jax.Array
  proprio: jax.Array
  proprio_mask: jax.Array
  T_world_cam: jax.Array
  T_base_cam: jax.Array
  K: jax.Array
  J: jax.Array
  p0_world: jax.Array
  p1_world: jax.Array
  R_world: jax.Array
  gripper: jax.Array


def ego_camera_pose(path: jax.Array, t_s: jax.Array, centre: jax.Array) -> tuple[jax.Array, jax.Array]:
  """A smooth random egocentric camera path (head-mounted, looking at the table).

  Args:
    path: ``(10,)`` amplitudes ``[0:3]`` (m), angular rates ``[3:6]`` (rad/s),
      phases ``[6:9]`` (rad), gaze offset ``[9]`` (m).
    t_s: time (s).
    centre: ``(3,)`` nominal eye position (m).

  Returns:
    ``pos (3,)`` and MuJoCo-convention body ``quat_wxyz (4,)`` (camera looks
    along the body's -z, y up).
  """
  eye = centre + path[0:3] * jnp.sin(path[3:6] * t_s + path[6:9])
  target = jnp.array([0.0, 0.0, scenes_lib.TABLE_TOP_Z]) + path[9] * jnp.sin(0.7 * t_s + path[6:9])
  T_cv = geometry.look_at(eye, target)
  R_mj = T_cv[:3, :3] @ jnp.diag(jnp.array([1.0, -1.0, -1.0], T_cv.dtype))
  return eye, geometry.matrix_to_quat(R_mj)


class Env:
  """A batch of tabletop episodes of one task on one embodiment.

  The embodiment is resolved once, here: the scene, its robot geometry and
  the command-slot wiring are built from the registered
  :class:`~ucag_jax.embodiments.Embodiment` and passed down as objects.

  Args:
    embodiment: registry name (its scene comes from :func:`scenes.get_scene`).
    task: a task object with ``sample(key, scene)`` and
      ``success(static, params, qpos)`` (see :mod:`ucag_jax.sim.tasks`).
    backend: ``"mjx"`` or ``"c"`` (:data:`BACKENDS`); default :func:`default_backend`.
    image_size: square image side S of the views.
    render_config: a :class:`render.RenderConfig` (lights, shadows, ...).
    nthread: C backend: rollout threads (default: every CPU this process may use).
  """

  def __init__(self, embodiment: str, task, backend: str | None = None, image_size: int = 64,
               render_config: render.RenderConfig | None = None, nthread: int | None = None):
    self.backend = backend or default_backend()
    self.engine = physics_module(self.backend)  # the backend's physics module (load / init / step / qpos / poses)
    self.scene = scenes_lib.get_scene(embodiment)
    self.emb: embodiments.Embodiment = self.scene.emb
    self.task = task
    self.model = self.scene.model
    self.static = self.scene.static
    self.robot = self.scene.robot_geometry()
    self.image_size = int(image_size)
    self.render_config = render_config or render.RenderConfig(size=self.image_size)
    if self.render_config.size != self.image_size:
      self.render_config = self.render_config.replace(size=self.image_size)
    self.render_model = render.RenderModel.from_mujoco(self.model)
    self.camera_ids = np.array(self.scene.camera_ids, np.int32)
    self._mocap = self.scene.mocap_id
    m = self.model
    # Command slot -> actuator (position actuators on the slot's joint).
    slot_act = np.zeros(layout.COMMAND_DIM, np.int32)
    has_act = np.zeros(layout.COMMAND_DIM, bool)
    joint_act = {int(m.actuator_trnid[a, 0]): a for a in range(m.nu)
                 if int(m.actuator_trntype[a]) == int(mujoco.mjtTrn.mjTRN_JOINT)}
    for slot, jname in self.scene_command_joints().items():
      jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, jname)
      if jid in joint_act:
        slot_act[slot], has_act[slot] = joint_act[jid], True
    self.slot_act, self.slot_has_act = slot_act, has_act
    self._slot_onehot = np.zeros((layout.COMMAND_DIM, m.nu))
    self._slot_onehot[np.flatnonzero(has_act), slot_act[has_act]] = 1.0
    # Arm joints that a random start pose moves (not the hands, waist or base).
    self._jit_cache: dict = {}
    self._arm_slots = (np.asarray(self.robot.command_mask, bool) & has_act
                       & layout.command_block_mask(("left_arm", "right_arm")))
    self.ctrl_lo = np.where(m.actuator_ctrllimited, m.actuator_ctrlrange[:, 0], -np.inf)
    self.ctrl_hi = np.where(m.actuator_ctrllimited, m.actuator_ctrlrange[:, 1], np.inf)
    self.sys = self.engine.load(m, nthread)
    if self.backend == "mjx":
      self._ctrl_dtype = self.engine.make_data(self.sys).ctrl.dtype
    else:
      pos0, quat0 = np.zeros((m.nmocap, 3)), np.zeros((m.nmocap, 4))
      for bid in np.flatnonzero(m.body_mocapid >= 0):
        pos0[m.body_mocapid[bid]], quat0[m.body_mocapid[bid]] = m.body_pos[bid], m.body_quat[bid]
      self._mocap_batch = jax.jit(jax.vmap(
          lambda path, t: self._mocap_at(path, t, jnp.asarray(pos0), jnp.asarray(quat0))))
    emb = self.emb
    self._kp_chain = (kinematics.chain_from_model(m, [self.scene.robot_prefix + k for k in emb.keypoint_sites])
                      if emb.keypoint_sites else None)
    self._observe = jax.jit(jax.vmap(self._observe_from_poses))
    self._success = jax.jit(jax.vmap(lambda params, qpos: self.task.success(self.static, params, qpos)))

  def __repr__(self):
    return (f"Env({self.scene.embodiment!r}, task={getattr(self.task, 'name', self.task)!r}, "
            f"backend={self.backend!r}, control={CONTROL_HZ:g} Hz x {N_SUBSTEPS} substeps)")

  def scene_command_joints(self) -> dict[int, str]:
    """Command slot -> joint name inside the scene model."""
    return {s: self.scene.robot_prefix + j for s, j in self.emb.command_joints().items()}

  # ---- shared pieces (pure JAX, one environment) -------------------------------------------
  def targets(self, ctrl, command_80, mask_80):
    """``ctrl (nu,)`` with the active slots of ``command_80 (80,)`` (``mask_80 (80,)``) written into their
    actuators' targets, clipped to ctrlrange (pure jnp; inactive slots keep their targets)."""
    use = jnp.asarray(mask_80, bool) & self.slot_has_act
    A = jnp.asarray(self._slot_onehot, jnp.asarray(ctrl).dtype)  # (80, nu)
    used = (use.astype(A.dtype) @ A) > 0
    new = jnp.where(used, jnp.where(use, command_80, 0.0).astype(A.dtype) @ A, ctrl)
    return jnp.clip(new, self.ctrl_lo, self.ctrl_hi)

  def initial(self, key, task_id=None):
    """One episode's ``params`` (the task's layout), home ``qpos (nq,)`` with the objects placed, and the
    moving camera's ``cam_path (10,)`` (zeros without one), from its key (pure; vmap it).

    ``task_id``: ``()`` int, the episode's task when the env's task is a
    :class:`~ucag_jax.sim.tasks.TaskSwitch` (several tasks, one compile); None otherwise."""
    k_task, k_cam = jax.random.split(key)
    params = (self.task.sample(k_task, self.scene) if task_id is None
              else self.task.sample(k_task, self.scene, task_id=task_id))
    qpos = jnp.asarray(self.scene.home_qpos)
    for i, a in enumerate(self.static.object_qpos_adr):
      qpos = qpos.at[a:a + 7].set(params.object_qpos[i])
    u = jax.random.uniform(k_cam, (10,))
    cam_path = jnp.concatenate([0.03 + 0.05 * u[0:3], 0.5 + 1.0 * u[3:6], 2 * jnp.pi * u[6:9],
                                0.02 + 0.04 * u[9:10]])
    cam_path = cam_path if self._mocap is not None else jnp.zeros(10)
    return params, qpos, cam_path

  def start_pose(self, key, qpos, ctrl, start_noise_rad: float) -> tuple[jax.Array, jax.Array]:
    """A random start pose of one environment near home (pure jnp; vmap it).

    Each arm joint (left/right arm command slots; not hands, waist or base) is
    offset by ``U(-σ, σ)`` rad from ``qpos``, clipped to its joint limits, and
    its actuator target is set to the new position (the arm holds it, no jump
    at the first step). The draw uses ``fold_in(key, _START_POSE_STREAM)``, so
    it is fixed by the episode key and the layout (drawn from ``key`` itself)
    is the same with and without it.

    Args:
      key: the episode's PRNG key (as given to ``reset``).
      qpos: ``(nq,)`` the start positions (home pose, objects placed).
      ctrl: ``(nu,)`` the start actuator targets (home).
      start_noise_rad: σ (static float >= 0); 0 returns the inputs.

    Returns:
      ``qpos (nq,)`` and ``ctrl (nu,)``.
    """
    if not start_noise_rad:
      return qpos, ctrl
    arm = np.flatnonzero(self._arm_slots)  # static: the arm slots and their qpos addresses
    u = jax.random.uniform(jax.random.fold_in(key, _START_POSE_STREAM), (layout.COMMAND_DIM,),
                           minval=-1.0, maxval=1.0)
    s80 = anchors_lib.state_from_qpos(self.robot, qpos)
    s80 = jnp.clip(s80 + start_noise_rad * u, jnp.asarray(self.robot.q_lo), jnp.asarray(self.robot.q_hi))
    qpos = qpos.at[np.asarray(self.robot.slot_qpos_adr)[arm]].set(s80[arm].astype(qpos.dtype))
    return qpos, self.targets(ctrl, s80, jnp.asarray(self._arm_slots))

  def _mocap_at(self, cam_path, t_s, mocap_pos, mocap_quat):
    if self._mocap is None:
      return mocap_pos, mocap_quat
    centre = jnp.asarray(self.model.body_pos[mujoco.mj_name2id(
        self.model, mujoco.mjtObj.mjOBJ_BODY, self.scene.moving_camera_body)])
    pos, quat = ego_camera_pose(cam_path, t_s, centre)
    return mocap_pos.at[self._mocap].set(pos), mocap_quat.at[self._mocap].set(quat)

  # ---- MJX: pure single-environment functions ----------------------------------------------------
  def reset_one(self, key, start_noise_rad: float = 0.0) -> EnvState:
    """MJX: one environment at its initial state (pure; vmap for batches).

    ``start_noise_rad`` (static): a random arm start pose, :meth:`start_pose`."""
    params, qpos, cam_path = self.initial(key)
    qpos, ctrl = self.start_pose(key, qpos, jnp.asarray(self.scene.home_ctrl, self._ctrl_dtype), start_noise_rad)
    return self.reset_from_one(params, qpos, cam_path, ctrl)

  def reset_from_one(self, params, qpos, cam_path, ctrl) -> EnvState:
    """MJX: one environment started at ``qpos (nq,)`` holding ``ctrl (nu,)`` (pure)."""
    d0 = self.engine.make_data(self.sys)
    mpos, mquat = self._mocap_at(cam_path, jnp.zeros(()), d0.mocap_pos, d0.mocap_quat)
    d = self.engine.init(self.sys, qpos, ctrl, mpos, mquat)
    ok = self.task.success(self.static, params, d.qpos)
    return EnvState(physics=d, qpos=d.qpos, ctrl=d.ctrl, task=params, cam_path=cam_path,
                    step=jnp.zeros((), jnp.int32), success=ok, ever_success=ok)

  def step_one(self, state: EnvState, command_80: jax.Array, mask_80: jax.Array) -> EnvState:
    """MJX: one control step of one environment (pure; vmap/scan it)."""
    d = state.physics
    ctrl = self.targets(state.ctrl, command_80, mask_80).astype(d.ctrl.dtype)
    t_next = (state.step + 1).astype(d.time.dtype) / CONTROL_HZ
    mpos, mquat = self._mocap_at(state.cam_path, t_next, d.mocap_pos, d.mocap_quat)
    d = self.engine.step(self.sys, d, ctrl, mpos, mquat, N_SUBSTEPS)
    ok = self.task.success(self.static, state.task, d.qpos)
    return state.replace(physics=d, qpos=d.qpos, ctrl=ctrl, step=state.step + 1, success=ok,
                         ever_success=state.ever_success | ok)

  def _jitted(self, key, make):
    """One compile per key and env."""
    if key not in self._jit_cache:
      self._jit_cache[key] = make()
    return self._jit_cache[key]

  def cached(self, key: tuple, make: Callable[[], Any]):
    """``make()`` once per ``key`` and env, kept with the env (jitted functions built on this env by other
    modules, e.g. evaluation's device reset: one compile per env, freed with it)."""
    return self._jitted(key, make)

  # ---- C: batched host functions --------------------------------------------------------------
  def _c_mocap(self, cam_path, t_s):
    """C: every environment's mocap poses at times ``t_s (B,)`` (float64), or (None, None)."""
    if not self.model.nmocap:
      return None, None
    mpos, mquat = self._mocap_batch(jnp.asarray(cam_path), jnp.asarray(t_s))
    return np.asarray(mpos, np.float64), np.asarray(mquat, np.float64)

  def _c_reset_from(self, params, qpos, cam_path, ctrl) -> EnvState:
    B = qpos.shape[0]
    phys = self.engine.init(self.sys, qpos, ctrl, *self._c_mocap(cam_path, jnp.zeros(B)))
    qpos = self.engine.qpos(self.sys, phys)
    ok = np.asarray(self._success(params, jnp.asarray(qpos)))
    return EnvState(physics=phys, qpos=qpos, ctrl=ctrl, task=params, cam_path=cam_path,
                    step=np.zeros(B, np.int32), success=ok, ever_success=ok.copy())

  def _c_step(self, state: EnvState, command_80, mask_80) -> EnvState:
    # Same rule as targets(), in float64 numpy (the C engine's precision).
    use = np.asarray(mask_80, bool) & self.slot_has_act
    used = (use.astype(float) @ self._slot_onehot) > 0
    ctrl = np.where(used, np.where(use, np.asarray(command_80, np.float64), 0.0) @ self._slot_onehot,
                    np.asarray(state.ctrl, np.float64))
    ctrl = np.clip(ctrl, self.ctrl_lo, self.ctrl_hi)
    mocap = self._c_mocap(state.cam_path, (np.asarray(state.step) + 1) / CONTROL_HZ)
    phys = self.engine.step(self.sys, state.physics, ctrl, *mocap, N_SUBSTEPS)
    qpos = self.engine.qpos(self.sys, phys)
    ok = np.asarray(self._success(state.task, jnp.asarray(qpos)))
    return state.replace(physics=phys, qpos=qpos, ctrl=ctrl, step=state.step + 1, success=ok,
                         ever_success=np.asarray(state.ever_success) | ok)

  # ---- the batched API (both backends) ----------------------------------------------------------
  def reset(self, keys, start_noise_rad: float = 0.0) -> EnvState:
    """``keys (B, 2)`` → batched :class:`EnvState` on this env's backend.

    ``start_noise_rad``: each episode's arm starts at a random pose near home
    (:meth:`start_pose`, fixed by its key); 0 (default): at home.
    """
    noise = float(start_noise_rad)
    if not (np.isfinite(noise) and noise >= 0):
      raise ValueError(f"start_noise_rad must be a finite number >= 0, got {start_noise_rad}")
    if self.backend == "mjx":
      return self._jitted(("mjx_reset", noise), lambda: jax.jit(jax.vmap(lambda k: self.reset_one(k, noise))))(keys)
    params, qpos, cam_path = jax.vmap(self.initial)(keys)
    B = qpos.shape[0]
    ctrl = np.broadcast_to(self.scene.home_ctrl, (B, self.model.nu)).copy()
    if noise:
      start = self._jitted(("start_pose", noise),
                           lambda: jax.jit(jax.vmap(lambda k, q, c: self.start_pose(k, q, c, noise))))
      qpos, new = start(jnp.asarray(keys), qpos, jnp.asarray(ctrl))
      arm_act = self.slot_act[self._arm_slots]
      ctrl[:, arm_act] = np.asarray(new, np.float64)[:, arm_act]  # the others keep their float64 values
    return self._c_reset_from(params, np.asarray(qpos, np.float64), np.asarray(cam_path, np.float64), ctrl)

  def reset_from(self, params, qpos, cam_path, ctrl) -> EnvState:
    """A batch started at given positions and targets instead of the task's layout at home.

    Args:
      params: the episodes' task parameters (leading B), e.g. from :meth:`initial`.
      qpos: ``(B, nq)`` start positions; ctrl: ``(B, nu)`` start actuator targets.
      cam_path: ``(B, 10)`` the moving camera's paths (zeros without one).
    """
    if self.backend == "mjx":
      reset = self._jitted(("mjx_reset_from",), lambda: jax.jit(jax.vmap(self.reset_from_one)))
      return reset(params, jnp.asarray(qpos), jnp.asarray(cam_path), jnp.asarray(ctrl))
    return self._c_reset_from(params, np.asarray(qpos, np.float64), np.asarray(cam_path, np.float64),
                              np.asarray(ctrl, np.float64))

  def step(self, state: EnvState, command_80, mask_80) -> EnvState:
    """One control step of every environment: ``command_80, mask_80 (B, 80)``.

    Active slots become position targets of their actuators (inactive slots
    keep the previous target), then ``N_SUBSTEPS`` physics steps.
    """
    for name, x in (("command_80", command_80), ("mask_80", mask_80)):
      if np.shape(x)[-1:] != (layout.COMMAND_DIM,):
        raise ValueError(f"{name} must have shape (B, 80), got {np.shape(x)}")
    if self.backend == "mjx":
      return self._jitted(("mjx_step",), lambda: jax.jit(jax.vmap(self.step_one)))(state, command_80, mask_80)
    return self._c_step(state, command_80, mask_80)

  #: The same methods under their earlier names.
  reset_batch = reset
  step_batch = step

  # ---- observations ------------------------------------------------------------------------
  def poses(self, state: EnvState):
    """Geom and camera poses ``(B, G, 3), (B, G, 3, 3), (B, C, 3), (B, C, 3, 3)``."""
    if self.backend == "mjx":
      return self.engine.poses(self.sys, state.physics)
    mocap = self._c_mocap(state.cam_path, np.asarray(state.step) / CONTROL_HZ)
    return self.engine.poses(self.sys, state.physics, *mocap)

  def mocap_poses(self, state: EnvState) -> tuple[np.ndarray, np.ndarray]:
    """``mocap_pos (B, M, 3)`` and ``mocap_quat (B, M, 4)`` (wxyz) of every environment now.

    With ``qpos`` they fix every view (the moving camera rides a mocap body);
    ``M`` = 0 for scenes without mocap bodies.
    """
    B = np.shape(state.qpos)[0]
    M = self.model.nmocap
    if M == 0:
      return np.zeros((B, 0, 3)), np.zeros((B, 0, 4))
    if self.backend == "mjx":
      return np.asarray(state.physics.mocap_pos), np.asarray(state.physics.mocap_quat)
    return self._c_mocap(state.cam_path, np.asarray(state.step) / CONTROL_HZ)

  def _observe_from_poses(self, qpos, geom_xpos, geom_xmat, cam_xpos, cam_xmat):
    return self.observe_one(qpos, geom_xpos, geom_xmat, cam_xpos, cam_xmat)[0]

  def observe_one(self, qpos, geom_xpos, geom_xmat, cam_xpos, cam_xmat, *, view0_delta=None, K0=None,
                  geom_rgba=None, lights=None, render_views: bool = True) -> tuple[Obs, jax.Array]:
    """One environment's :class:`Obs` from its poses (pure; vmap it), with optional overrides.

    Args:
      qpos: ``(nq,)``; geom_xpos ``(G, 3)``, geom_xmat ``(G, 3, 3)``; cam_xpos
        ``(C, 3)``, cam_xmat ``(C, 3, 3)`` (after kinematics).
      view0_delta: ``(4, 4)`` ``T_cam_newcam`` applied to view 0's pose (a
        perturbed camera); K0: ``(3, 3)`` view 0's intrinsics instead of the model's.
      geom_rgba: ``(G, 4)`` geom colours instead of the model's; lights: a
        :class:`render.Lights` instead of the render config's.
      render_views: False: no ray casting; ``rgb``, ``depth_m`` and the geom ids
        are zeros (a controller that reads only the geometry, e.g. the device expert's loop).

    Returns:
      the :class:`Obs` and the views' geom-id images ``(K, S, S)`` int32.
    """
    state80 = anchors_lib.state_from_qpos(self.robot, qpos)
    # Anchors from the full qpos (joints without a command slot — the human
    # hand's wrist and fingers — move them too).
    q = kinematics.q_from_qpos(self.robot.chain, qpos)
    pos, R = kinematics.fk(self.robot.chain, q)
    J = translation.anchor_jacobian(self.robot.chain, q, self.robot)
    T_world_base = geometry.se3_from_rt(R[anchors_lib.SITE_BASE], pos[anchors_lib.SITE_BASE])
    arms = (0, 1)  # the anchor chain always holds two arms (a single arm's twice)
    p0 = pos[jnp.array([anchors_lib.site_p0(a) for a in arms])]
    p1 = pos[jnp.array([anchors_lib.site_p1(a) for a in arms])]
    R_m = R[jnp.array([anchors_lib.site_frame(a) for a in arms])]
    grip = anchors_lib.gripper_openness(self.robot, state80)
    if self._kp_chain is not None:  # human hand: anchors from the 21 keypoints
      kp, _ = kinematics.fk(self._kp_chain, kinematics.q_from_qpos(self._kp_chain, qpos))
      h0, h1, hR, hg = anchors_lib.human_anchors(kp)
      p0, p1 = jnp.stack([h0, h0]), jnp.stack([h1, h1])
      R_m, grip = jnp.stack([hR, hR]), jnp.stack([hg, hg])
    T_base_world = geometry.se3_inverse(T_world_base)
    cams = jnp.asarray(self.camera_ids)
    T_wc = jax.vmap(render.camera_pose)(cam_xpos[cams], cam_xmat[cams])
    Ks = jax.vmap(lambda c: render.camera_intrinsics(self.render_model, c, self.image_size))(cams)
    if view0_delta is not None:
      T_wc = T_wc.at[0].set(T_wc[0] @ jnp.asarray(view0_delta, T_wc.dtype))
    if K0 is not None:
      Ks = Ks.at[0].set(jnp.asarray(K0, Ks.dtype))
    rm = self.render_model if geom_rgba is None else self.render_model.replace(geom_rgba=geom_rgba)
    rcfg = self.render_config if lights is None else self.render_config.replace(lights=lights)
    if render_views:
      frames = jax.vmap(lambda T, K: render.render(rm, rcfg,
                                                   geom_xpos.astype(jnp.float32), geom_xmat.astype(jnp.float32),
                                                   T.astype(jnp.float32), K.astype(jnp.float32)))(T_wc, Ks)
    else:
      S, nK = self.image_size, len(self.camera_ids)
      frames = render.Frame(rgb=jnp.zeros((nK, S, S, 3), jnp.uint8), depth_m=jnp.zeros((nK, S, S), jnp.float32),
                            geom_id=jnp.zeros((nK, S, S), jnp.int32))
    obs = Obs(rgb=frames.rgb, depth_m=frames.depth_m, view_mask=jnp.ones(len(self.camera_ids), bool),
              proprio=state80, proprio_mask=jnp.asarray(self.robot.command_mask),
              T_world_cam=T_wc, T_base_cam=jax.vmap(lambda T: geometry.se3_compose(T_base_world, T))(T_wc),
              K=Ks, J=J, p0_world=p0, p1_world=p1, R_world=R_m, gripper=grip)
    return obs, frames.geom_id

  def observe(self, state: EnvState) -> Obs:
    """Batched observations of every environment (renders the K views)."""
    gx, gm, cx, cm = self.poses(state)
    return self._observe(jnp.asarray(state.qpos), jnp.asarray(gx), jnp.asarray(gm), jnp.asarray(cx),
                         jnp.asarray(cm))

  def instruction(self, state: EnvState, b: int = 0, paraphrase: int = 0, heldout: bool = False) -> str:
    """The language instruction of environment ``b`` (host side)."""
    params = jax.tree_util.tree_map(lambda x: np.asarray(x)[b], state.task)
    return self.task.instruction(params, paraphrase, heldout=heldout)


def rollout(env: Env, policy: Callable, state: EnvState, n_steps: int):
  """Run ``n_steps`` control steps of every environment.

  ``policy(state, t) -> (command_80 (B, 80), mask_80 (B, 80))`` is a pure JAX
  function on the MJX backend (the loop is one ``lax.scan``, vmapped inside
  ``step``) and any callable on the C backend (a Python loop over steps,
  threaded over environments by ``mujoco.rollout``).

  Returns:
    ``(final_state, success (n_steps, B) bool)``.
  """
  if env.backend == "mjx":
    step = jax.vmap(env.step_one)

    def body(s, t):
      cmd, mask = policy(s, t)
      s = step(s, cmd, mask)
      return s, s.success

    return jax.lax.scan(body, state, jnp.arange(n_steps))
  succ = []
  for t in range(n_steps):
    cmd, mask = policy(state, t)
    state = env.step(state, np.asarray(cmd), np.asarray(mask))
    succ.append(np.asarray(state.success))
  return state, np.stack(succ)
