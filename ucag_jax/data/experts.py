"""Scripted experts: per-task phase plans, batched rollouts, and the :class:`~ucag_jax.data.schema.Episode` s they make.

A *plan* turns one environment's start state into a :class:`~ucag_jax.sim.scripted.Script`
(world-frame p1 targets and gripper openness per phase); the resolved-rate
controller of :mod:`ucag_jax.sim.scripted` follows it (robots through
``ucag_jax.translate``, the human hand through its wrist slides, hinges and
finger curl; a hand plan may target the wrist instead, ``Script.track_p0``).
Plans are registered per task and embodiment family; the built-in ones live in
:mod:`ucag_jax.data.plans_single_arm` (panda, human hand) and
:mod:`ucag_jax.data.plans_bimanual` (bimanual, humanoid), imported on the first
lookup:

>>> @register("pick_cube", families=("single_arm",))
... def plan_pick_cube(scene, task, params, p1_world, R_world, qpos):
...   ...  # -> scripted.Script

The plan signature is fixed::

    plan_fn(scene, task, params, p1_world (2, 3), R_world (2, 3, 3), qpos (nq,)) -> scripted.Script

one environment, pure jnp in the arrays (it is vmapped over environments);
``params`` is that environment's :class:`~ucag_jax.sim.tasks.TaskParams`,
``p1_world`` / ``R_world`` its anchors and manipulator frames at the start
(``Obs``), ``qpos`` its model positions (object poses). The number of phases
and ``phase_end`` are static per task (Python ints): ``phase_end[-1]`` is the
episode's maximum length in control steps. :func:`script_from_phases` builds a
``Script`` from a list of :class:`Phase`.

Episode end. An episode ends once the task's success check (``EnvState.success``)
has held for ``settle_steps`` consecutive control steps while the plan's last
phase is in force (so a place ends after the release, not when the cube first
touches the plate), or at ``phase_end[-1]``. It is a success if the check holds
at its end. A plan registered with an ``end_phase`` may end from that phase on:
its later phases are a second attempt, run only by episodes the first one did
not finish. A plan registered with a ``replan_phase`` (one phase index or
several) is planned again when each of those phases begins (:meth:`Expert.replan`). :func:`run` rolls a batch to the end; :func:`to_episodes` turns its
successful environments into schema-valid episodes (failures are counted, not
stored).

Frames. Episode frame ``t`` holds the observation after ``t`` control steps
and ``command[t]``, the joint targets in force during the next step (the last
frame repeats the targets in force). T = steps taken + 1.

Noise injection (DART-style recovery labels). With ``run(..., action_noise_rad=σ)``
each step's arm targets get i.i.d. N(0, σ²) noise (per episode, seeded by its
key) before they are executed, so the episode visits states off the clean
path; ``command[t]`` on those slots is then the expert's own command for the
state it was in, not the noisy target executed. Hand and other slots are not
perturbed. The human hand has no commands and takes no noise.

Start poses. With ``run(..., start_noise_rad=σ)`` every episode starts from
a random arm configuration near home (each arm joint uniform within ±σ rad,
clipped to its limits, its actuator target set to it; fixed by the episode's
key, the layout unchanged: ``Env.start_pose``), so the state at ``t = 0`` does
not tell where the arm will go. The plans start from the anchors they are
given. The human hand has no arm joints and always starts at home.

Gripper labels. ``Episode.gripper`` (γ, 1 open, 0 closed) of a robot is the
*commanded* gripper: the hand-slot targets in force at each frame (frame 0:
the start targets; frame ``t >= 1``: ``command[t - 1]``), mapped to [0, 1] by
the robot's ``hand_open`` / ``hand_closed`` values (``anchors.gripper_openness``)
— the inverse of what ``ucag_jax.translate`` does with γ, so translating a
label chunk gives back the commanded gripper slots. (The measured finger
opening would read γ ≈ 0.5 on a grasped 4 cm cube, which translates to no
squeeze.) The observation's ``Obs.gripper`` stays the measured opening. The
human hand's γ is its thumb–index tip distance normalised by that hand's own
open (fingers straight) and closed (tips nearest) distances
(:func:`hand_grip_span_m`), so 1 is open and 0 closed as for the robots.

Human hand (domain ``"human"``): no commands (``command`` zeros, every mask
False), no proprioception, no base (``base_valid`` False) and no Jacobian
(``J`` zeros, ``J_valid`` False); ``keypoints_cam (T, 21, 3)`` are the 21
MediaPipe keypoints in view 0's camera frame (the egocentric camera, as a
hand tracker returns them) and ``keypoints_px (T, 21, 2)`` their pixels in
view 0. ``depth=False`` gives the RGB-only variant: no ``depth_m``, no
``keypoints_cam``, the xyz channel invalid.

Shapes: B environments, T frames, K views, S image side, P phases, nq/nu model
sizes, M mocap bodies.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax import anchors as anchors_lib
from ucag_jax import embodiments
from ucag_jax import kinematics
from ucag_jax import layout
from ucag_jax.data import schema
from ucag_jax.sim import envs
from ucag_jax.sim import scripted

#: Consecutive successful control steps (in the last phase) that end an episode.
DEFAULT_SETTLE_STEPS = 5

PlanFn = Callable[..., scripted.Script]

_PLANS: dict[tuple[str, str], PlanFn] = {}
#: (task, family) -> the phases (ascending) from which the plan is re-planned on the state of that moment.
_REPLAN: dict[tuple[str, str], tuple[int, ...]] = {}
#: (task, family) -> the first phase in which a settled success ends the episode (absent: the last).
_END: dict[tuple[str, str], int] = {}
#: Modules whose import registers the built-in plans (loaded on first lookup).
_BUILTIN_PLAN_MODULES = ("ucag_jax.data.plans_single_arm", "ucag_jax.data.plans_bimanual")


# ---- registry ---------------------------------------------------------------------------------------


def _families(families: str | Sequence[str]) -> tuple[str, ...]:
  fams = (families,) if isinstance(families, str) else tuple(families)
  if not fams:
    raise ValueError("register: give at least one embodiment family")
  for f in fams:
    if f not in embodiments.FAMILIES:
      raise ValueError(f"unknown embodiment family {f!r}; expected one of {embodiments.FAMILIES}")
  return fams


def register(task_name: str, families: str | Sequence[str], *,
             replan_phase: int | Sequence[int] | None = None,
             end_phase: int | None = None) -> Callable[[PlanFn], PlanFn]:
  """Decorator: ``plan_fn`` is the expert plan of ``task_name`` on these embodiment families.

  Args:
    task_name: a name from :func:`ucag_jax.sim.tasks.names`.
    families: one family or several (``"single_arm"``, ``"bimanual"``,
      ``"humanoid"``, ``"human_hand"``); registering a (task, family) pair twice
      raises.
    replan_phase: static; when phase ``replan_phase`` begins, the plan is called
      again with the start anchors and the object poses of that moment, and
      its phases from ``replan_phase`` on replace the old ones (what has
      happened stays; see :meth:`Expert.replan`). For a second stage that
      depends on where the first one left an object. A sequence of phase
      indices re-plans at each of them in turn (each re-plan keeps every
      phase before it, those of earlier re-plans included). None: planned once.
    end_phase: static; the first phase in which a success that has held for
      ``settle_steps`` ends the episode (module docstring, "Episode end").
      For a plan whose later phases are a second attempt, run only by
      episodes the first one did not finish. None: the last phase.
  """
  from ucag_jax.sim import tasks
  tasks.get_task(task_name)  # raises for unknown tasks, listing the known ones
  fams = _families(families)
  phases = _replan_phases(replan_phase)
  if end_phase is not None and int(end_phase) < 0:
    raise ValueError(f"end_phase must be >= 0, got {end_phase}")

  def deco(fn: PlanFn) -> PlanFn:
    for f in fams:
      if (task_name, f) in _PLANS and _PLANS[(task_name, f)] is not fn:
        raise ValueError(f"an expert plan for task {task_name!r} on family {f!r} is already registered "
                         f"({_PLANS[(task_name, f)].__module__}.{_PLANS[(task_name, f)].__name__})")
      _PLANS[(task_name, f)] = fn
      if not phases:
        _REPLAN.pop((task_name, f), None)
      else:
        _REPLAN[(task_name, f)] = phases
      if end_phase is None:
        _END.pop((task_name, f), None)
      else:
        _END[(task_name, f)] = int(end_phase)
    return fn

  return deco


def _replan_phases(replan_phase) -> tuple[int, ...]:
  """``register``'s ``replan_phase`` as a sorted tuple of distinct phase indices (empty: none)."""
  if replan_phase is None:
    return ()
  raw = (replan_phase,) if np.ndim(replan_phase) == 0 else tuple(replan_phase)
  phases = tuple(int(k) for k in raw)
  if not phases:
    raise ValueError("replan_phase: give None or at least one phase")
  if min(phases) < 1:
    raise ValueError(f"replan_phase must be >= 1 (phase 0 is the first plan), got {replan_phase}")
  if len(set(phases)) != len(phases):
    raise ValueError(f"replan_phase: phases repeat in {replan_phase}")
  return tuple(sorted(phases))


def _load_builtin_plans() -> None:
  """Import the modules that register the built-in plans (once)."""
  import importlib
  for mod in _BUILTIN_PLAN_MODULES:
    try:
      importlib.import_module(mod)
    except ModuleNotFoundError as e:  # not written yet: only its own absence is tolerated
      if e.name != mod:
        raise


def registered() -> tuple[tuple[str, str], ...]:
  """Every registered ``(task_name, family)`` pair, sorted."""
  _load_builtin_plans()
  return tuple(sorted(_PLANS))


def get_plan(task_name: str, embodiment: str) -> PlanFn:
  """The plan of ``task_name`` for ``embodiment`` (a registry name; its family picks the plan).

  Raises:
    KeyError: no plan for that task and family (the message lists what exists).
  """
  _load_builtin_plans()
  family = embodiments.get(embodiment).family
  try:
    return _PLANS[(task_name, family)]
  except KeyError:
    have = sorted(t for t, f in _PLANS if f == family)
    raise KeyError(f"no expert plan for task {task_name!r} on {embodiment!r} (family {family!r}); "
                   f"plans for that family: {have}") from None


def get_end_phase(task_name: str, embodiment: str) -> int | None:
  """The first phase in which a settled success ends an episode of ``task_name`` on ``embodiment``
  (``register``'s ``end_phase``); None: the plan's last phase."""
  get_plan(task_name, embodiment)  # raises for a missing plan
  return _END.get((task_name, embodiments.get(embodiment).family))


def get_replan_phases(task_name: str, embodiment: str) -> tuple[int, ...]:
  """The phases (ascending) at which the plan of ``task_name`` on ``embodiment`` is re-planned (empty: none)."""
  get_plan(task_name, embodiment)  # raises for a missing plan
  return _REPLAN.get((task_name, embodiments.get(embodiment).family), ())


def get_replan_phase(task_name: str, embodiment: str) -> int | None:
  """The first re-plan phase of the plan of ``task_name`` on ``embodiment`` (None: planned once;
  :func:`get_replan_phases` gives all of them)."""
  phases = get_replan_phases(task_name, embodiment)
  return phases[0] if phases else None


# ---- building scripts ----------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Phase:
  """One phase of a plan (the arrays may be traced; ``steps`` and ``align`` are static).

  Attributes:
    target_world: ``(2, 3)`` p1 target of each manipulator (m); a single
      manipulator may give ``(3,)`` (the second row copies it, inactive).
    gamma: ``(2,)`` or ``()`` gripper / hand openness in [0, 1].
    steps: control steps the phase lasts.
    align: per manipulator, line the gripper's yaw up with the object
      (``Script.yaw_target_rad``) during this phase.
    max_step_m: p1 step clip in this phase (m per control step).
    hinge_rad: ``(3,)`` human hand only: wrist hinge targets (rad).
  """

  target_world: jax.Array
  gamma: jax.Array | float
  steps: int
  align: tuple[bool, bool] = (False, False)
  max_step_m: float = scripted.DEFAULT_MAX_STEP_M
  hinge_rad: jax.Array | tuple[float, float, float] = (0.0, 0.0, 0.0)


def script_from_phases(phases: Sequence[Phase], active: Sequence[bool] = (True, False),
                       yaw_target_rad: jax.Array | None = None,
                       yaw_period_rad: Sequence[float] | None = None, track_p0: bool = False,
                       approach_world: jax.Array | None = None) -> scripted.Script:
  """A :class:`~ucag_jax.sim.scripted.Script` (P = ``len(phases)``) from its phases (one environment).

  Args:
    phases: in order; ``phase_end`` is the running sum of their ``steps``.
    active: ``(2,)`` static, manipulators that are driven.
    yaw_target_rad: ``(2,)`` object yaw each gripper aligns with (phases with
      ``align``); default zeros.
    yaw_period_rad: ``(2,)`` static symmetry period of those yaws (see
      :class:`~ucag_jax.sim.scripted.Script`); default: square footprints.
    track_p0: static, human hand only: the targets are for the wrist p0.
    approach_world: ``(3,)`` one direction (world) every manipulator frame's
      approach axis (z, p0 → p1) turns towards in every phase
      (``Script.approach_world``; e.g. straight down for a top grasp, so a
      gripper that starts tilted comes upright); None: the frames keep
      their approach.
  """
  if not phases:
    raise ValueError("a plan needs at least one phase")
  targets, gammas = [], []
  for ph in phases:
    t = jnp.asarray(ph.target_world)
    if t.shape == (3,):
      t = jnp.stack([t, t])
    if t.shape != (2, 3):
      raise ValueError(f"Phase.target_world must have shape (3,) or (2, 3), got {t.shape}")
    targets.append(t)
    gammas.append(jnp.broadcast_to(jnp.asarray(ph.gamma, t.dtype), (2,)))
    if int(ph.steps) < 1:
      raise ValueError(f"Phase.steps must be >= 1, got {ph.steps}")
  target = jnp.stack(targets)
  dtype = target.dtype
  yaw = jnp.zeros(2, dtype) if yaw_target_rad is None else jnp.asarray(yaw_target_rad, dtype)
  approach = None
  if approach_world is not None:
    a = jnp.asarray(approach_world, dtype)
    if a.shape != (3,):
      raise ValueError(f"approach_world must have shape (3,), got {a.shape}")
    approach = jnp.broadcast_to(a, (len(phases), 2, 3))
  return scripted.Script(
      target_world=target, gamma=jnp.stack(gammas), approach_world=approach,
      phase_end=jnp.asarray(np.cumsum([int(p.steps) for p in phases]), jnp.int32),
      active=jnp.asarray(np.asarray(active, bool)), yaw_target_rad=yaw,
      align=jnp.asarray(np.array([p.align for p in phases], bool)),
      max_step_m=jnp.asarray([p.max_step_m for p in phases], dtype),
      hinge_rad=jnp.stack([jnp.asarray(p.hinge_rad, dtype) for p in phases]),
      yaw_period_rad=None if yaw_period_rad is None else jnp.asarray(yaw_period_rad, dtype), track_p0=track_p0)


def object_pose(scene, qpos: jax.Array, name: str) -> tuple[jax.Array, jax.Array]:
  """``pos (3,)`` (m) and yaw about world z ``()`` (rad) of object ``name`` in ``qpos (nq,)``."""
  pose = scene.static.object_poses(qpos)[scene.static.object_index(name)]
  return pose[:3], scripted._yaw_rad(pose[3:7])


def chosen_object(scene, qpos: jax.Array, names: Sequence[str], index: jax.Array) -> tuple[jax.Array, jax.Array]:
  """``pos (3,)`` and yaw ``()`` of ``names[index]`` (``index`` may be traced, e.g. ``params.choice[0]``)."""
  poses = scene.static.object_poses(qpos)[jnp.asarray([scene.static.object_index(n) for n in names])]
  pose = poses[index]
  return pose[:3], scripted._yaw_rad(pose[3:7])


# ---- the batched expert -------------------------------------------------------------------------------------


class Expert:
  """The scripted expert of one :class:`~ucag_jax.sim.envs.Env` (its task and embodiment).

  >>> expert = Expert(env)
  >>> state = env.reset_batch(keys); obs = env.observe(state)
  >>> scripts = expert.scripts(state, obs)
  >>> state = expert.step(scripts, state, obs, t)  # t = 0, 1, ...

  Args:
    env: the environment (either backend).
    view: camera whose frame robot motions are expressed in.
    settle_steps: see the module docstring.

  Raises:
    KeyError: there is no plan for the env's task on its embodiment.
  """

  def __init__(self, env, view: int = 0, settle_steps: int = DEFAULT_SETTLE_STEPS):
    self.env = env
    self.scene = env.scene
    self.task = env.task
    self.embodiment = self.scene.embodiment
    self.plan_fn = get_plan(self.task.name, self.embodiment)
    self.replan_phases = get_replan_phases(self.task.name, self.embodiment)
    self.replan_phase = self.replan_phases[0] if self.replan_phases else None  # the first (None: none)
    self.end_phase = get_end_phase(self.task.name, self.embodiment)
    self.settle_steps = int(settle_steps)
    self.is_hand = self.scene.family == "human_hand"
    # The controller's own ArmPlans only set defaults the expert's scripts override.
    plans = (scripted.ArmPlan("hold"),) if self.is_hand else None
    self.controller = scripted.Controller(env, view=view, plans=plans)
    scene, task, plan_fn = self.scene, self.task, self.plan_fn
    self._plan = jax.jit(jax.vmap(lambda params, p1, R, q: plan_fn(scene, task, params, p1, R, q)))
    self._splice = jax.jit(_splice_from, static_argnums=2)
    emb = embodiments.get(self.embodiment)
    self.arm_valid = np.arange(2) < len(emb.manipulators)
    self._kp = None
    self.grip_span_m = scripted.hand_grip_span_m(self.scene) if self.is_hand else None
    if not self.is_hand:
      robot = env.robot
      self._openness = jax.jit(jax.vmap(lambda s80: anchors_lib.gripper_openness(robot, s80)))
    if emb.keypoint_sites:
      chain = kinematics.chain_from_model(self.scene.model, [self.scene.robot_prefix + k for k in emb.keypoint_sites])
      self._kp = jax.jit(jax.vmap(lambda q: kinematics.fk(chain, q[chain.qpos_adr])[0]))

  def scripts(self, state, obs) -> scripted.Script:
    """The batch's scripts (leading B axis) from the start state and observation."""
    _, p1 = self.controller.anchors(state, obs)
    return self._plan(state.task, p1, jnp.asarray(obs.R_world), jnp.asarray(state.qpos))

  def replan_steps(self, scripts: scripted.Script) -> tuple[int, ...]:
    """The control steps at which :meth:`replan` is due, one per ``replan_phases`` entry (the
    start of that phase), ascending; empty for a plan made once."""
    ends = np.asarray(scripts.phase_end)
    out = []
    for k in self.replan_phases:
      if k >= ends.shape[-1]:
        raise ValueError(f"replan_phase {k} of {self.task.name!r} on {self.embodiment!r}: its plan "
                         f"has only {ends.shape[-1]} phases")
      at = ends[..., k - 1].reshape(-1)
      if (at != at[0]).any():
        raise ValueError("a re-planned task needs the same phase lengths in every environment")
      out.append(int(at[0]))
    return tuple(out)

  def end_start(self, scripts: scripted.Script) -> np.ndarray:
    """``(B,)`` the control step from which a settled success ends each episode: the start of
    phase ``end_phase`` (default the last phase)."""
    ends = np.asarray(scripts.phase_end)
    k = ends.shape[-1] - 1 if self.end_phase is None else self.end_phase
    if k >= ends.shape[-1]:
      raise ValueError(f"end_phase {k} of {self.task.name!r} on {self.embodiment!r}: its plan has only "
                       f"{ends.shape[-1]} phases")
    return ends[..., k - 1].reshape(-1) if k > 0 else np.zeros(ends[..., 0].size, np.int64)

  def replan_step(self, scripts: scripted.Script) -> int | None:
    """The control step at which the first :meth:`replan` is due (the start of phase
    ``replan_phase``), or None (:meth:`replan_steps` gives every one)."""
    steps = self.replan_steps(scripts)
    return steps[0] if steps else None

  def replan(self, scripts: scripted.Script, state, p1_start: jax.Array, R_start: jax.Array,
             phase: int | None = None) -> scripted.Script:
    """``scripts`` with phases from ``phase`` on planned again on ``state``'s object poses.

    Args:
      scripts: the batch's current scripts (leading B).
      state: the batch's ``EnvState`` now (its ``qpos`` gives the object poses).
      p1_start: ``(B, 2, 3)`` the grasp anchors the first plan was made with (world, m).
      R_start: ``(B, 2, 3, 3)`` the manipulator frames it was made with.
      phase: one of ``replan_phases``; default the first (``replan_phase``).
    """
    if not self.replan_phases:
      return scripts
    phase = self.replan_phase if phase is None else int(phase)
    if phase not in self.replan_phases:
      raise ValueError(f"phase {phase} is not a re-plan phase of {self.task.name!r} on {self.embodiment!r} "
                       f"({self.replan_phases})")
    new = self._plan(state.task, jnp.asarray(p1_start), jnp.asarray(R_start), jnp.asarray(state.qpos))
    return self._splice(scripts, new, phase)

  def step(self, scripts: scripted.Script, state, obs, t: int):
    """One control step of every environment; returns the next ``EnvState``."""
    return self.controller.step(scripts, state, obs, t)

  def commanded_gripper(self, targets_80: np.ndarray) -> np.ndarray:
    """``(N, 2)`` γ of robot joint targets ``(N, 80)``: each manipulator's hand slots mapped to
    [0, 1] by its ``hand_open`` / ``hand_closed`` (the inverse of ``translate``'s γ map)."""
    if self.is_hand:
      raise ValueError("the human hand has no command slots; use hand_gripper")
    return np.asarray(self._openness(jnp.asarray(targets_80)))

  def hand_gripper(self, keypoints_world: np.ndarray) -> np.ndarray:
    """``(N,)`` γ of the human hand from its keypoints ``(N, 21, 3)``: the thumb–index tip
    distance normalised by this hand's own closed / open distances (:func:`scripted.hand_grip_span_m`)."""
    closed_m, open_m = self.grip_span_m
    d = np.linalg.norm(keypoints_world[:, 4] - keypoints_world[:, 8], axis=-1)
    return np.clip((d - closed_m) / (open_m - closed_m), 0.0, 1.0)

  def keypoints_world(self, qpos: np.ndarray) -> np.ndarray:
    """``(N, 21, 3)`` the hand's MediaPipe keypoints (world, m) from ``qpos (N, nq)``; human hand only."""
    if self._kp is None:
      raise ValueError(f"{self.embodiment!r} has no hand keypoints")
    return np.asarray(self._kp(jnp.asarray(qpos)))


#: The :class:`~ucag_jax.sim.scripted.Script` fields with a phase axis (axis 1 when batched).
_PER_PHASE_FIELDS = ("target_world", "gamma", "align", "max_step_m", "hinge_rad", "approach_world", "closing_world")


def _splice_from(old: scripted.Script, new: scripted.Script, phase: int) -> scripted.Script:
  """``old``'s phases before ``phase`` and ``new``'s from it on (batched scripts, phase axis 1); the
  per-script fields (``active``, yaw targets and periods) are ``new``'s, ``phase_end`` is shared."""
  def pick(a, b):
    if a is None:
      return None
    keep = (jnp.arange(a.shape[1]) < phase).reshape((1, -1) + (1,) * (a.ndim - 2))
    return jnp.where(keep, a, b)
  fields = {name: pick(getattr(old, name), getattr(new, name)) for name in _PER_PHASE_FIELDS}
  fields.update(active=new.active, yaw_target_rad=new.yaw_target_rad, yaw_period_rad=new.yaw_period_rad)
  return dataclasses.replace(old, **fields)


@dataclasses.dataclass(frozen=True)
class ExpertRun:
  """A rolled-out batch (host side, numpy).

  Attributes:
    embodiment, task: names.
    success: ``(B,)`` bool, the success check at each episode's end.
    n_frames: ``(B,)`` int frames of each episode (steps taken + 1).
    success_step: ``(B,)`` int first control step with success, -1 if none.
    seeds: ``(B,)`` int seeds (-1 when only keys were given).
    params: the batch's ``TaskParams`` (numpy leaves, leading B).
    frames: None (``record=False``) or per-field arrays ``(B, T_max, ...)``:
      the :class:`~ucag_jax.sim.envs.Obs` fields, ``qpos (B, T_max, nq)``,
      ``ctrl_80 (B, T_max, 80)`` targets in force at each frame, ``mocap_pos``,
      ``mocap_quat``, and with action noise ``label_80 (B, T_max - 1, 80)``
      the expert's command at each step; frames from ``n_frames`` on were
      stepped after that episode had ended (the batch runs in lockstep) and
      are not part of it.
    action_noise_rad: the σ the run's arm targets were perturbed with (0: none).
    start_noise_rad: the σ of the run's random arm start poses (0: home).
  """

  embodiment: str
  task: str
  success: np.ndarray
  n_frames: np.ndarray
  success_step: np.ndarray
  seeds: np.ndarray
  params: object
  frames: dict | None = None
  action_noise_rad: float = 0.0
  start_noise_rad: float = 0.0

  @property
  def n_steps(self) -> np.ndarray:
    """``(B,)`` control steps of each episode."""
    return self.n_frames - 1


_OBS_FIELDS = ("rgb", "depth_m", "view_mask", "proprio", "T_world_cam", "T_base_cam", "K", "J", "p0_world",
               "p1_world", "R_world", "gripper")


def seed_keys(seeds: Sequence[int]) -> np.ndarray:
  """``(B, 2)`` uint32 PRNG keys of integer seeds (what :func:`run` and ``Env.reset_batch`` take)."""
  return np.asarray(jax.vmap(jax.random.PRNGKey)(jnp.asarray(np.asarray(seeds, np.int64), jnp.uint32)))


def run(env, keys, record: bool = True, *, seeds: Sequence[int] | None = None, expert: Expert | None = None,
        settle_steps: int | None = None, action_noise_rad: float = 0.0,
        start_noise_rad: float = 0.0) -> ExpertRun:
  """Roll a batch of expert episodes to their ends (see the module docstring).

  Args:
    env: the environment.
    keys: ``(B, 2)`` PRNG keys, one per episode (:func:`seed_keys`).
    record: keep every frame's observation and state (for :func:`to_episodes`).
      Without it nothing is kept but the outcome (render with a small
      ``image_size`` then: the controller still observes every step).
    seeds: ``(B,)`` the integer seeds behind ``keys``, stored in the episodes.
    expert: reuse an :class:`Expert` of this env (saves its compilation).
    settle_steps: default the expert's.
    action_noise_rad: σ of the noise added to the executed arm targets
      (module docstring, "Noise injection"); 0 (default): none.
    start_noise_rad: σ of the random arm start pose (module docstring, "Start
      poses"); 0 (default): every episode starts at home.
  """
  if not (np.isfinite(action_noise_rad) and action_noise_rad >= 0):
    raise ValueError(f"action_noise_rad must be a finite number >= 0, got {action_noise_rad}")
  expert = expert or Expert(env)
  settle = expert.settle_steps if settle_steps is None else int(settle_steps)
  keys = np.asarray(keys)
  B = keys.shape[0]
  seeds = np.full(B, -1, np.int64) if seeds is None else np.asarray(seeds, np.int64)
  if seeds.shape != (B,):
    raise ValueError(f"seeds must have shape ({B},), got {seeds.shape}")
  state = env.reset_batch(keys, start_noise_rad=start_noise_rad)
  obs = env.observe(state)
  scripts = expert.scripts(state, obs)
  p1_start, R_start = expert.controller.anchors(state, obs)[1], jnp.asarray(obs.R_world)  # what the plan saw
  replan_at = dict(zip(expert.replan_steps(scripts), expert.replan_phases))  # control step -> phase
  phase_end = np.asarray(scripts.phase_end)
  n_max = int(phase_end[:, -1].max())
  last_start = expert.end_start(scripts)
  streak = np.zeros(B, np.int64)
  done = np.zeros(B, bool)
  n_frames = np.full(B, n_max + 1, np.int64)
  success = np.zeros(B, bool)
  success_step = np.full(B, -1, np.int64)
  rec: dict[str, list] = {}

  def snapshot(state, obs):
    if not record:
      return
    for k in _OBS_FIELDS:
      rec.setdefault(k, []).append(np.asarray(getattr(obs, k)))
    rec.setdefault("qpos", []).append(np.asarray(state.qpos, np.float64))
    rec.setdefault("ctrl_80", []).append(np.asarray(scripted.targets_80(env, jnp.asarray(state.ctrl))))
    mpos, mquat = env.mocap_poses(state)
    rec.setdefault("mocap_pos", []).append(mpos)
    rec.setdefault("mocap_quat", []).append(mquat)

  noisy = action_noise_rad > 0 and not expert.controller.is_hand
  if noisy:
    arm = np.asarray(env.robot.command_mask) & layout.command_block_mask(("left_arm", "right_arm"))
    rngs = [np.random.default_rng(np.asarray(k, np.uint32).tolist()) for k in keys]  # per episode: by its key

  snapshot(state, obs)
  for t in range(n_max):
    if t in replan_at:
      scripts = expert.replan(scripts, state, p1_start, R_start, replan_at[t])
    if noisy:
      cmd, mask = expert.controller.command(scripts, state, obs, t)
      noise = np.stack([r.normal(0.0, action_noise_rad, layout.COMMAND_DIM) for r in rngs]) * (arm & mask)
      state = env.step_batch(state, cmd + noise, mask)
    else:
      state = expert.step(scripts, state, obs, t)
    obs = env.observe(state)
    snapshot(state, obs)
    if noisy and record:  # the expert's command where noise went in, the targets in force (just recorded) elsewhere
      rec.setdefault("label_80", []).append(np.where(arm & mask, cmd, rec["ctrl_80"][-1]))
    ok = np.asarray(state.success, bool)
    success_step = np.where((success_step < 0) & ok & ~done, t + 1, success_step)
    streak = np.where(ok, streak + 1, 0)
    end = ~done & (t + 1 >= last_start) & (streak >= settle)
    n_frames = np.where(end, t + 2, n_frames)
    success = np.where(end, True, success)
    done |= end
    if done.all():
      break
  # Episodes that ran to the end: success is the check at the last step.
  success = np.where(done, success, np.asarray(state.success, bool))
  frames = None
  if record:
    frames = {k: np.stack(v, axis=1) for k, v in rec.items()}
  params = jax.tree_util.tree_map(np.asarray, state.task)
  return ExpertRun(embodiment=expert.embodiment, task=expert.task.name, success=success, n_frames=n_frames,
                   success_step=success_step, seeds=seeds, params=params, frames=frames,
                   action_noise_rad=float(action_noise_rad) if noisy else 0.0,
                   start_noise_rad=float(start_noise_rad) if not expert.controller.is_hand else 0.0)


def to_episodes(env, result: ExpertRun, *, depth: bool = True, rgb: bool = True, paraphrase: int = 0,
                expert: Expert | None = None) -> tuple[list[schema.Episode], int]:
  """Schema-valid :class:`~ucag_jax.data.schema.Episode` s of a run's successful environments.

  Args:
    env: the env the run used.
    result: :func:`run` with ``record=True``.
    depth: keep depth (and, for the human hand, 3-D keypoints); False gives
      the RGB-only variant (``depth_m`` None, xyz channel invalid).
    rgb: keep the rendered images.
    paraphrase: which of the task's training phrasings is ``meta.instruction``
      (the others become ``meta.paraphrases``).
    expert: reuse an :class:`Expert` of this env (hand keypoint FK).

  Returns:
    ``(episodes, n_failed)``.
  """
  if result.frames is None:
    raise ValueError("to_episodes needs a run recorded with record=True")
  expert = expert or Expert(env)
  scene, task = env.scene, env.task
  emb = embodiments.get(scene.embodiment)
  is_hand = emb.family == "human_hand"
  domain = schema.FAMILY_DOMAIN[emb.family]
  fr = result.frames
  arm_valid = np.arange(2) < len(emb.manipulators)
  cmd_mask = np.zeros(layout.COMMAND_DIM, bool) if is_hand else np.asarray(env.robot.command_mask, bool)
  B, T_max = fr["qpos"].shape[:2]
  if is_hand:  # the whole batch at once: one compile per run shape, not one per episode length
    kp_all = expert.keypoints_world(fr["qpos"].reshape(B * T_max, -1)).reshape(B, T_max, 21, 3)
    grip_all = expert.hand_gripper(kp_all.reshape(B * T_max, 21, 3)).reshape(B, T_max)
  else:  # γ of the targets in force at each frame (module docstring, "Gripper labels")
    in_force = fr["ctrl_80"].copy()
    if "label_80" in fr:  # noise-injected: the expert's commands (the hand slots carry no noise anyway)
      in_force[:, 1:] = fr["label_80"]
    grip_all = expert.commanded_gripper(in_force.reshape(B * T_max, -1)).reshape(B, T_max, 2) * arm_valid
  episodes = []
  for b in np.flatnonzero(result.success):
    T = int(result.n_frames[b])
    get = lambda k: fr[k][b, :T]
    params = jax.tree_util.tree_map(lambda x: x[b], result.params)
    phrases = task.instructions(params)
    instruction = phrases[paraphrase % len(phrases)]
    others = tuple(p for p in phrases if p != instruction)
    T_wc = get("T_world_cam").astype(np.float32)
    moves = bool(np.abs(T_wc[:, 0] - T_wc[:1, 0]).max() > 1e-6)  # view 0's camera, the motion frame
    channel = np.broadcast_to(arm_valid[None, :, None], (T, 2, 3)).copy()
    if not depth:
      channel[..., 0] = False
    if "label_80" in fr:  # noise-injected: the expert's commands, not the noisy targets executed
      lab = fr["label_80"][b, :T - 1].astype(np.float32)
      command = np.concatenate([lab, lab[-1:]], axis=0)
    else:
      ctrl80 = get("ctrl_80").astype(np.float32)
      command = np.concatenate([ctrl80[1:], ctrl80[-1:]], axis=0)
    extra = {}
    gripper = grip_all[b, :T] if not is_hand else np.repeat(grip_all[b, :T, None], 2, axis=1)  # rows as in Obs
    if is_hand:
      command = np.zeros_like(command)
      kp_w = kp_all[b, :T]  # (T, 21, 3)
      T_cw = np.linalg.inv(T_wc[:, 0].astype(np.float64))  # view 0: world -> camera
      kp_c = np.einsum("tij,tkj->tki", T_cw[:, :3, :3], kp_w) + T_cw[:, None, :3, 3]
      K0 = get("K")[:, 0].astype(np.float64)
      uvw = np.einsum("tij,tkj->tki", K0, kp_c)
      extra["keypoints_px"] = (uvw[..., :2] / uvw[..., 2:3]).astype(np.float32)
      if depth:
        extra["keypoints_cam"] = kp_c.astype(np.float32)
    meta = schema.EpisodeMeta(
        embodiment=scene.embodiment, domain=domain, task=task.name, instruction=instruction, paraphrases=others,
        source="sim", fps=float(envs.CONTROL_HZ), camera_names=tuple(scene.cameras), camera_moves=moves, success=True,
        seed=int(result.seeds[b]), image_size=int(env.image_size),
        named_objects=tuple(task.named_objects(np.asarray(params.choice))))
    ep = schema.Episode(
        meta=meta,
        proprio=np.zeros((T, layout.COMMAND_DIM), np.float32) if is_hand else get("proprio").astype(np.float32),
        proprio_mask=np.zeros(layout.COMMAND_DIM, bool) if is_hand else np.asarray(env.robot.command_mask, bool),
        command=command, command_mask=cmd_mask,
        p0_world=get("p0_world").astype(np.float32), p1_world=get("p1_world").astype(np.float32),
        R_world=get("R_world").astype(np.float32), gripper=gripper.astype(np.float32),
        arm_valid=arm_valid.copy(), channel_valid=channel, T_world_cam=T_wc,
        T_base_cam=get("T_base_cam").astype(np.float32), base_valid=np.asarray(not is_hand),
        K=get("K").astype(np.float32), view_valid=get("view_mask").astype(bool),
        J=np.zeros((T, 2, 9, layout.COMMAND_DIM), np.float32) if is_hand else get("J").astype(np.float32),
        J_valid=np.asarray(not is_hand), frame_valid=np.ones(T, bool),
        rgb=get("rgb").astype(np.uint8) if rgb else None,
        depth_m=get("depth_m").astype(np.float32) if depth else None,
        qpos=get("qpos").astype(np.float64), mocap_pos=get("mocap_pos").astype(np.float64),
        mocap_quat=get("mocap_quat").astype(np.float64), **extra)
    episodes.append(schema.validate_episode(ep, f"{scene.embodiment}/{task.name}/seed {int(result.seeds[b])}"))
  return episodes, int(np.sum(~np.asarray(result.success, bool)))


