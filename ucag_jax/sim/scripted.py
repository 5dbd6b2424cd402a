"""Scripted pick-and-lift and push motions on the tabletop scenes (demos and smoke tests).

A :class:`Script` is a list of phases; each holds a world-frame target for the
grasp anchor p1 of each manipulator and a gripper openness γ. Every control
step the controller moves p1 by ``gain * (target - p1)``, clipped to
``max_step_m`` (2 cm, i.e. 0.4 m/s at 20 Hz):

* **robots** (panda, aloha, arx, gr1) — a resolved-rate controller built only
  from the library. The step's world displacement ``Δp_world`` is expressed in
  the main camera's frame, ``Δp_cam = R_world_camᵀ Δp_world`` (view 0 of
  :class:`~ucag_jax.sim.envs.Obs`), and written as a one-step motion chunk
  ``g (1, 30)`` with the same ``Δp`` for p0 and p1 (a pure translation: the
  wrist keeps its orientation), ``Δψ = 0`` and γ. ``ucag_jax.translate`` maps
  it to joint commands with that camera's ``T_base_cam`` and the anchor
  Jacobian ``J`` from ``Env.observe`` (so ``translate`` sees exactly what a
  camera-centric policy would give it). The joint reference ``state`` passed
  to ``translate`` is the *current joint targets* (``EnvState.ctrl`` in the
  80-d layout), so ``u_t = u_{t-1} + Δu_t`` integrates: position actuators that
  lag under gravity still converge on the Cartesian target.
* **human hand** — it has no command slots (``Env`` maps none to actuators),
  so :func:`hand_ctrl` writes ``EnvState.ctrl`` directly: the wrist's three
  slide actuators move by ``A⁻¹ Δp_world`` (``A`` the slides' world axes: the
  same resolved-rate rule with the exact, constant Jacobian of p1 on the
  slides), the wrist hinges hold the plan's fixed angles and the finger flexion
  actuators follow ``(1 - γ) * curl``. :meth:`Controller.step` then steps the
  env with an empty command mask, which keeps ``ctrl`` as written. The hand's
  anchors are p0 = kp00 and p1 = (kp04 + kp08) / 2 by FK (:func:`hand_anchors`),
  not ``Obs``'s (see there).

Per family (:data:`PLANS`): the single arm and the bimanual robots pick a cube
each and lift it (above → down → close → lift); the humanoid's right hand
picks the carton and lifts it while its left hand holds still; the human hand
rolls its wrist 90 degrees and sweeps a cube sideways with the back of the
hand. Nothing guarantees success; the motions are meant to visibly move an
object.

Shapes: B batch, P phases (4), O objects, nu actuators, F finger actuators.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from ucag_jax import _pytree
from ucag_jax import geometry
from ucag_jax import kinematics
from ucag_jax import layout
from ucag_jax import translation

DEFAULT_MAX_STEP_M = 0.02  # per control step (0.4 m/s at 20 Hz)
DEFAULT_GAIN = 0.5  # fraction of the remaining error commanded per step (damps actuator lag)
MAX_YAW_STEP_RAD = 0.15  # per control step
MAX_TILT_STEP_RAD = 0.1  # per control step, approach axis turning towards Script.approach_world
MAX_HINGE_STEP_RAD = 0.1  # per control step, human-hand wrist hinges following Script.hinge_rad
MAX_CURL_STEP_RAD = 0.1  # per control step, human-hand finger flexion (scripts with hinge_rad)
MAX_SLIDE_LEAD_M = 0.03  # human-hand wrist slide targets never lead the slides by more


# ---- plans (static, per embodiment) ------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class ArmPlan:
  """What one manipulator does.

  Attributes:
    kind: ``"grasp"`` (above, down, close, lift), ``"push"`` (above the start,
      down beside the object, sweep along ``push_dir``, up) or ``"hold"``.
    obj: target object name (unused for ``"hold"``).
    grasp_dz_m: p1 height above the object's origin when closing (m).
    push_dir: ``(2,)`` world xy unit direction of the sweep.
    push_back_m: p1 starts this far behind the object's origin along ``push_dir`` (m).
    push_z_m: p1 height above the table top while sweeping (m).
    push_lateral_m: p1 offset perpendicular to ``push_dir`` (to the left of it) (m).
    sweep_m: how far past its start p1 sweeps (m).
    lift_m: how far a grasp lifts (m).
    align_yaw: grasp only: turn the gripper about the vertical, while above
      and going down, until a horizontal axis of its frame lines up with the
      object's faces (mod 90 deg; objects with a square footprint).
    hand_hinge_rad: human hand only: targets of the wrist hinges (x, y, z
      axes, applied in that order from the wrist slides outwards) (rad).
  """

  kind: str
  obj: str = ""
  grasp_dz_m: float = 0.0
  push_dir: tuple[float, float] = (1.0, 0.0)
  push_back_m: float = 0.08
  push_z_m: float = 0.03
  push_lateral_m: float = 0.0
  sweep_m: float = 0.15
  lift_m: float = 0.15
  align_yaw: bool = True
  hand_hinge_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)


#: Per embodiment, the plan of each manipulator (left first).
PLANS: dict[str, tuple[ArmPlan, ...]] = {
    "panda": (ArmPlan("grasp", "cube_green"),),  # the red cube sits next to the bread
    "aloha": (ArmPlan("grasp", "cube_red"), ArmPlan("grasp", "cube_blue")),
    "arx": (ArmPlan("grasp", "cube_red"), ArmPlan("grasp", "cube_blue")),
    "gr1": (ArmPlan("hold"), ArmPlan("grasp", "carton", grasp_dz_m=0.01, lift_m=0.08, align_yaw=False)),
    # Karate chop: the hand rolled +90 deg about x (palm towards +y, thumb up, fingers along +x),
    # the back of the hand sweeps the green cube towards -y (the right target region). p1 (the
    # thumb-index midpoint) sits 0.14 m ahead of, 0.025 m beside and 0.06 m above the wrist then.
    "human_hand": (ArmPlan("push", "cube_green", push_dir=(0.0, -1.0), push_back_m=0.08, push_z_m=0.115,
                           push_lateral_m=0.09, sweep_m=0.2, hand_hinge_rad=(np.pi / 2, 0.0, 0.0)),),
}
#: Joints the scripted motion leaves alone, per embodiment. GR1's waist yaw and roll have so
#: much leverage that damped least squares twists the torso to reach; with the whole waist
#: frozen, the wrist (roll/pitch within ±0.37 rad) cannot keep the hand's orientation and the
#: hand turns over. Waist pitch stays free.
FROZEN_JOINTS: dict[str, tuple[str, ...]] = {"gr1": ("waist_roll",)}


def frozen_slots(embodiment: str) -> tuple[int, ...]:
  """Command slots of :data:`FROZEN_JOINTS` for an embodiment."""
  from ucag_jax import embodiments
  slot_of = {j: s for s, j in embodiments.get(embodiment).command_joints().items()}
  return tuple(slot_of[j] for j in FROZEN_JOINTS.get(embodiment, ()))


# Phase lengths in control steps (20 Hz).
_GRASP_STEPS = (20, 18, 12, 30)  # above, down, close, lift
_PUSH_STEPS = (20, 15, 30, 15)  # above start, down, sweep, up
_ABOVE_M = 0.12


def phase_steps(plans: Sequence[ArmPlan]) -> tuple[int, ...]:
  """Control steps of each of the four phases for these plans (grasp or push; "hold" follows)."""
  kinds = {p.kind for p in plans} - {"hold"}
  if len(kinds) > 1:
    raise ValueError(f"mixing plan kinds {sorted(kinds)} in one script is not supported")
  return _PUSH_STEPS if kinds == {"push"} else _GRASP_STEPS


@_pytree.dataclass
class Script:
  """A phased target schedule for the grasp anchors (one environment; stack for B).

  Attributes:
    target_world: ``(P, 2, 3)`` p1 target of each manipulator per phase (m).
    gamma: ``(P, 2)`` gripper openness per phase.
    phase_end: ``(P,)`` int32 first control step after each phase; the last
      phase holds for any later step.
    active: ``(2,)`` bool manipulators that are driven (a ``"hold"`` arm is driven
      to stay where it started; an absent second arm is not).
    yaw_target_rad: ``(2,)`` object yaw about world z the gripper lines up with.
    align: ``(P, 2)`` bool, phases in which it does.
    max_step_m: optional ``(P,)`` per-phase clip of the p1 step (m per control
      step); None: the controller's ``max_step_m``.
    hinge_rad: optional ``(P, 3)`` human hand only: wrist hinge targets (x, y,
      z) per phase, approached at :data:`MAX_HINGE_STEP_RAD` per step; None:
      the fixed ``hinge_rad`` given to :func:`hand_ctrl` (set at once).
    yaw_period_rad: optional ``(2,)`` symmetry period of each object's yaw:
      the gripper's closing axis (its frame's x) lines up with the yaw target
      modulo this (pi: an elongated object, grasped across). None: a square
      footprint (:func:`yaw_error_rad`).
    approach_world: optional ``(P, 2, 3)`` unit direction (world) each
      manipulator frame's z axis (the approach, p0 → p1) turns towards in each
      phase, at most :data:`MAX_TILT_STEP_RAD` per step (:func:`tilt_step_rad`);
      p0 then moves differently from p1 (a rigid rotation about p1). None: the
      frame keeps its approach (Δp0 = Δp1).
    closing_world: optional ``(P, 2, 3)``, with ``approach_world`` only: the
      direction the frame's x axis (a gripper's closing direction, a hand's
      palm normal) turns towards, made orthogonal to the approach; the frame
      then turns to the full orientation (:func:`orient_step_rad`).
    track_p0: static, human hand only: ``target_world`` is for the wrist p0
      (kp00), not p1 (curling the fingers moves p1 relative to the wrist, and
      a p1 target would drag the wrist along while the hand closes).
  """

  target_world: jax.Array
  gamma: jax.Array
  phase_end: jax.Array
  active: jax.Array
  yaw_target_rad: jax.Array
  align: jax.Array
  max_step_m: jax.Array | None = None
  hinge_rad: jax.Array | None = None
  yaw_period_rad: jax.Array | None = None
  approach_world: jax.Array | None = None
  closing_world: jax.Array | None = None
  track_p0: bool = _pytree.static_field(default=False)


def _arm_phases(plan: ArmPlan, p1_world, obj_pos, table_z):
  """``targets (4, 3), gammas (4,)`` of one manipulator (jnp, traceable)."""
  up = jnp.array([0.0, 0.0, 1.0])
  if plan.kind == "grasp":
    at = obj_pos + plan.grasp_dz_m * up
    return jnp.stack([at + _ABOVE_M * up, at, at, at + plan.lift_m * up]), jnp.array([1.0, 1.0, 0.0, 0.0])
  if plan.kind == "push":
    d = jnp.array([plan.push_dir[0], plan.push_dir[1], 0.0])
    side = jnp.array([-plan.push_dir[1], plan.push_dir[0], 0.0])  # d rotated +90 deg about z
    start = obj_pos - plan.push_back_m * d + plan.push_lateral_m * side
    start = start.at[2].set(table_z + plan.push_z_m)
    end = start + plan.sweep_m * d
    return jnp.stack([start + _ABOVE_M * up, start, end, end + _ABOVE_M * up]), jnp.ones(4)
  if plan.kind == "hold":
    return jnp.stack([p1_world] * 4), jnp.ones(4)
  raise ValueError(f"unknown plan kind {plan.kind!r}")


def make_script(scene, p1_world: jax.Array, qpos: jax.Array, plans: Sequence[ArmPlan] | None = None) -> Script:
  """The :class:`Script` of one environment from its state at the start.

  Args:
    scene: the :class:`~ucag_jax.sim.scenes.Scene`.
    p1_world: ``(2, 3)`` grasp anchors now (``Obs.p1_world`` of one env).
    qpos: ``(nq,)`` model positions now (object poses are read from it).
    plans: per manipulator; default ``PLANS[scene.embodiment]``. When both
      arms act on an object each, each takes the one nearer its p1 (the
      names in the plans say which two objects, not which arm gets which).

  Pure jnp in ``p1_world`` and ``qpos`` (vmap for a batch).
  """
  plans = tuple(plans or PLANS[scene.embodiment])
  if len(plans) not in (1, 2):
    raise ValueError(f"need 1 or 2 arm plans, got {len(plans)}")
  static = scene.static
  obj = static.object_poses(qpos)  # (O, 7)
  poses = []  # (pos (3,), yaw ()) each manipulator works on
  for m, plan in enumerate(plans):
    if plan.kind == "hold":
      poses.append((p1_world[m], jnp.zeros(())))
    else:
      pose = obj[static.object_index(plan.obj)]
      poses.append((pose[:3], _yaw_rad(pose[3:7])))
  if len(plans) == 2 and plans[0].kind == plans[1].kind != "hold":
    # Two arms, two objects: each takes the nearer one (layouts may put them either side).
    keep = geometry.safe_norm(poses[0][0] - p1_world[0]) + geometry.safe_norm(poses[1][0] - p1_world[1])
    swap = geometry.safe_norm(poses[1][0] - p1_world[0]) + geometry.safe_norm(poses[0][0] - p1_world[1])
    a, b = poses
    poses = [jax.tree_util.tree_map(lambda x, y: jnp.where(swap < keep, y, x), a, b),
             jax.tree_util.tree_map(lambda x, y: jnp.where(swap < keep, x, y), a, b)]
  targets, gammas, actives, yaws, aligns = [], [], [], [], []
  for m in range(2):
    yaw, align = jnp.zeros(()), np.zeros(4, bool)
    if m < len(plans):
      plan = plans[m]
      pos, yaw = poses[m]
      t, g = _arm_phases(plan, p1_world[m], pos, static.table_top_z)
      active = True  # a held arm keeps its anchors in place (its rows constrain shared joints)
      if plan.kind == "grasp" and plan.align_yaw:
        align = np.array([True, True, False, False])  # above, down
    else:
      t, g, active = jnp.stack([p1_world[m]] * 4), jnp.ones(4), False
    targets.append(t)
    gammas.append(g)
    actives.append(active)
    yaws.append(yaw)
    aligns.append(align)
  return Script(target_world=jnp.stack(targets, axis=1), gamma=jnp.stack(gammas, axis=1),
                phase_end=jnp.asarray(np.cumsum(phase_steps(plans)), jnp.int32), active=jnp.asarray(actives),
                yaw_target_rad=jnp.stack(yaws), align=jnp.asarray(np.stack(aligns, axis=1)))


def _yaw_rad(quat_wxyz: jax.Array) -> jax.Array:
  """Rotation about world z of a (near-upright) body, from its ``quat_wxyz (4,)``."""
  w, x, y, z = quat_wxyz
  return geometry.safe_atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def phase_at(script: Script, t: jax.Array) -> jax.Array:
  """``()`` int: the phase in force at control step ``t`` (may be traced)."""
  return jnp.minimum(jnp.sum(t >= script.phase_end[:-1]), script.phase_end.shape[0] - 1)


def targets_at(script: Script, t: jax.Array) -> tuple[jax.Array, jax.Array]:
  """``p1 target (2, 3)`` and ``γ (2,)`` at control step ``t`` (int, may be traced)."""
  phase = phase_at(script, t)
  return script.target_world[phase], script.gamma[phase]


def yaw_error_rad(R_world: jax.Array, yaw_target_rad: jax.Array) -> jax.Array:
  """Rotation about world z that lines a gripper frame up with a square object, mod 90 deg.

  Args:
    R_world: ``(3, 3)`` the manipulator frame (columns: its axes in world).
    yaw_target_rad: ``()`` the object's yaw.

  Returns:
    ``()`` in ``[-pi/4, pi/4)``: of the frame's axes, the most horizontal one is
    compared with the object's x axis (either of a gripper's horizontal axes
    works for a square footprint).
  """
  k = jnp.argmin(jnp.abs(R_world[2]))
  v = R_world[:, k]
  e = yaw_target_rad - geometry.safe_atan2(v[1], v[0])
  return (e + jnp.pi / 4) % (jnp.pi / 2) - jnp.pi / 4


def step_limit_m(script: Script, phase: jax.Array, default_m: float) -> jax.Array:
  """``()`` the p1 step clip in force in ``phase``: the script's own, else ``default_m``."""
  if script.max_step_m is None:
    return jnp.asarray(default_m)
  return script.max_step_m[phase]


def axis_yaw_error_rad(R_world: jax.Array, yaw_target_rad: jax.Array, period_rad: jax.Array) -> jax.Array:
  """Rotation about world z that turns the frame's x axis to ``yaw_target_rad`` modulo ``period_rad``.

  Args:
    R_world: ``(3, 3)`` the manipulator frame (x: a gripper's closing direction).
    yaw_target_rad: ``()`` wanted yaw of that axis.
    period_rad: ``()`` the target's symmetry (pi for an axis without sign).

  Returns:
    ``()`` in ``[-period/2, period/2)``.
  """
  e = yaw_target_rad - geometry.safe_atan2(R_world[1, 0], R_world[0, 0])
  return (e + 0.5 * period_rad) % period_rad - 0.5 * period_rad


def clipped_step(p_world: jax.Array, target_world: jax.Array, max_step_m: float,
                 gain: float = DEFAULT_GAIN) -> jax.Array:
  """``(*, 3)`` ``gain * (target - p)``, its norm clipped to ``max_step_m``."""
  d = gain * (target_world - p_world)
  n = geometry.safe_norm(d, keepdims=True)  # safe: d = 0 when on target
  return d * jnp.minimum(1.0, max_step_m / jnp.maximum(n, 1e-9))


def tilt_step_rad(R_world: jax.Array, approach_world: jax.Array, gain: float = DEFAULT_GAIN) -> jax.Array:
  """``(3,)`` world rotation vector of one step turning the frame's z axis towards ``approach_world (3,)``.

  About ``z × a`` (the shortest way), ``gain`` times the angle between them,
  clipped to :data:`MAX_TILT_STEP_RAD`; zero when they agree. ``R_world (3, 3)``.
  """
  z = R_world[:, 2]
  a = geometry.normalize(approach_world)
  axis_sin = jnp.cross(z, a)  # |z × a| = sin of the angle
  sin = geometry.safe_norm(axis_sin)  # safe: zero when aligned
  angle = geometry.safe_atan2(sin, jnp.dot(z, a))
  step = jnp.minimum(gain * angle, MAX_TILT_STEP_RAD)
  return axis_sin * (step / jnp.maximum(sin, 1e-6))  # sin -> 0: angle -> 0 too, the ratio stays bounded


def orient_step_rad(R_world: jax.Array, approach_world: jax.Array, closing_world: jax.Array,
                    gain: float = DEFAULT_GAIN) -> jax.Array:
  """``(3,)`` world rotation vector of one step turning the frame ``R_world (3, 3)`` towards
  ``[x, z × x, z]`` (z = ``approach_world (3,)``, x = ``closing_world (3,)`` without its part
  along z): ``gain`` times the rotation's log, its norm clipped to :data:`MAX_TILT_STEP_RAD`."""
  z = geometry.normalize(approach_world)
  x = geometry.normalize(closing_world - jnp.dot(closing_world, z) * z)
  R_target = jnp.stack([x, jnp.cross(z, x), z], axis=1)
  w = gain * geometry.so3_log(R_target @ R_world.T)
  n = geometry.safe_norm(w)  # safe: zero on target
  return w * jnp.minimum(1.0, MAX_TILT_STEP_RAD / jnp.maximum(n, 1e-9))


# ---- robots: resolved-rate through translate ---------------------------------------------------


def motion_step(script: Script, t: jax.Array, p1_world: jax.Array, R_world: jax.Array, T_world_cam: jax.Array,
                max_step_m: float = DEFAULT_MAX_STEP_M,
                p0_world: jax.Array | None = None) -> tuple[jax.Array, jax.Array]:
  """The one-step motion chunk ``g (1, 30)`` and mask ``(1, 30)`` in the camera frame.

  Δp0 = Δp1 (translation); Δψ is zero, or while aligning the gripper's yaw,
  ``ω_z (z · a)``: the part of a rotation ``ω_z`` about world z that lies along
  the optical axis ``a`` (the only rotation the rows leave free once p0 and p1
  move together is the one about the p0→p1 axis, vertical for a top grasp).
  With ``script.approach_world``, the frame also turns by ``ω`` = tilt
  (:func:`tilt_step_rad`, or :func:`orient_step_rad` with ``closing_world``)
  + ``ω_z`` z about p1: ``Δp0 = Δp1 + ω × (p0 - p1)`` and ``Δψ = ω · a``, rows
  that one rigid motion satisfies.

  Args:
    script: one environment's :class:`Script`.
    t: control step.
    p1_world: ``(2, 3)`` grasp anchors now.
    R_world: ``(2, 3, 3)`` manipulator frames now (``Obs.R_world``).
    T_world_cam: ``(4, 4)`` the camera whose frame ``g`` is expressed in.
    p0_world: ``(2, 3)`` wrist anchors now; needed with ``script.approach_world``.
  """
  target, gamma = targets_at(script, t)
  phase = phase_at(script, t)
  dp_world = clipped_step(p1_world, target, step_limit_m(script, phase, max_step_m))  # (2, 3)
  dp_cam = dp_world @ T_world_cam[:3, :3]  # R_world_camᵀ Δp per row
  if script.yaw_period_rad is None:
    e = jax.vmap(yaw_error_rad)(R_world, script.yaw_target_rad)  # (2,)
  else:
    e = jax.vmap(axis_yaw_error_rad)(R_world, script.yaw_target_rad, script.yaw_period_rad)
  w_z = jnp.where(script.align[phase], jnp.clip(DEFAULT_GAIN * e, -MAX_YAW_STEP_RAD, MAX_YAW_STEP_RAD), 0.0)
  dpsi = (w_z * T_world_cam[2, 2]).astype(dp_cam.dtype)  # z · a, a = T_world_cam[:3, 2]
  dp0_cam = dp_cam
  if script.approach_world is not None:
    if p0_world is None:
      raise ValueError("a script with approach_world needs p0_world")
    if script.closing_world is None:
      omega = jax.vmap(tilt_step_rad)(R_world, script.approach_world[phase])  # (2, 3)
    else:
      omega = jax.vmap(orient_step_rad)(R_world, script.approach_world[phase], script.closing_world[phase])
    omega = omega + w_z[:, None] * jnp.array([0.0, 0.0, 1.0], omega.dtype)
    dp0_cam = (dp_world + jnp.cross(omega, p0_world - p1_world)) @ T_world_cam[:3, :3]
    dpsi = (omega @ T_world_cam[:3, 2]).astype(dp_cam.dtype)
  arm = layout.pack_arm(dp0_cam.astype(dp_cam.dtype), dp_cam, jnp.sin(dpsi), jnp.cos(dpsi),
                        gamma.astype(dp_cam.dtype))  # (2, 10)
  g = layout.pack_motion(arm[0], arm[1], jnp.zeros(10, arm.dtype))[None]
  arm_mask = jnp.arange(10) < 9  # Δp0, Δp1, sin, cos, γ (not the pad)
  mask = jnp.concatenate([arm_mask & script.active[0], arm_mask & script.active[1], jnp.zeros(10, bool)])
  return g, mask[None]


def robot_command(script: Script, robot, t: jax.Array, obs, targets_80: jax.Array, view: int = 0,
                  max_step_m: float = DEFAULT_MAX_STEP_M,
                  frozen: Sequence[int] = ()) -> tuple[jax.Array, jax.Array]:
  """One environment's joint command ``(80,)`` and mask ``(80,)`` for step ``t``.

  Args:
    script: this environment's :class:`Script`.
    robot: the env's :class:`~ucag_jax.anchors.RobotGeometry` (``Env.robot``).
    obs: this environment's :class:`~ucag_jax.sim.envs.Obs` (no batch axis).
    targets_80: ``(80,)`` joint targets in force (:func:`targets_80`), the
      reference ``translate`` adds ``Δu`` to.
    view: which camera's frame the motion is expressed in.
    frozen: command slots ``translate`` may not use (masked: their actuators
      keep their targets), e.g. :func:`frozen_slots`.
  """
  g, gmask = motion_step(script, t, obs.p1_world, obs.R_world, obs.T_world_cam[view], max_step_m,
                         p0_world=obs.p0_world)
  smask = jnp.asarray(robot.command_mask)
  if frozen:
    smask = smask.at[jnp.asarray(frozen)].set(False)
  cmd, mask = translation.translate(g, targets_80, obs.T_base_cam[view], obs.J, state_mask=smask,
                                    motion_mask=gmask, robot=robot)
  return cmd[0], mask[0]


def targets_80(env, ctrl: jax.Array) -> jax.Array:
  """``(*, 80)`` the actuator targets ``ctrl (*, nu)`` in the command layout (zeros off-slot)."""
  ctrl = jnp.asarray(ctrl)
  return jnp.where(jnp.asarray(env.slot_has_act), ctrl[..., jnp.asarray(env.slot_act)], 0.0)


# ---- human hand: direct actuator targets ---------------------------------------------------------

_HAND_SLIDES = ("hand_tx", "hand_ty", "hand_tz")
_HAND_HINGES = ("hand_rx", "hand_ry", "hand_rz")
# Flexion joints and their value at γ = 0 (a loose fist); abduction joints stay at 0. The
# thumb flexes only a little: further, it tucks under a grasped cube, which then rides on it
# and is flung off as the hand opens.
_HAND_CURL = {"thumb_cmc_flex": 0.2, "thumb_mcp": 0.24, "thumb_ip": 0.24,
              **{f"{f}_{j}": v for f in ("index", "middle", "ring", "pinky")
                 for j, v in (("mcp_flex", 1.2), ("pip", 1.4), ("dip", 1.0))}}


def hand_grip_span_m(scene, n: int = 41) -> tuple[float, float]:
  """The human hand's own ``(closed_m, open_m)`` thumb–index tip distances (host side).

  ``open_m``: fingers straight (the home pose, γ = 1); ``closed_m``: the
  nearest the tips come as the flexion joints curl from straight to
  :data:`_HAND_CURL` (γ = 0) in ``n`` even steps — the distance is not
  monotonic in the curl (fully curled, the index tip passes the thumb's),
  so the minimum, not the end, is "closed". γ labels of the hand normalise
  by these (the tips of this hand cannot meet: ``closed_m`` is ~4 cm).
  """
  m = scene.model
  d = mujoco.MjData(m)
  sites = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, scene.robot_prefix + k) for k in ("kp04", "kp08")]
  adr = [scene.robot_joint_qpos_adr(j) for j in _HAND_CURL]
  curl = np.array(list(_HAND_CURL.values()))
  dist = []
  for c in np.linspace(0.0, 1.0, n):
    d.qpos[:] = scene.home_qpos
    d.qpos[adr] = c * curl
    mujoco.mj_kinematics(m, d)
    dist.append(float(np.linalg.norm(d.site_xpos[sites[0]] - d.site_xpos[sites[1]])))
  return min(dist), dist[0]


@_pytree.dataclass
class HandActuators:
  """The human hand's actuators (``human_hand`` scene) and its anchor sites.

  Attributes:
    anchor_chain: kinematics chain of the MediaPipe sites kp00 (wrist), kp04
      (thumb tip), kp08 (index tip), FK from the model ``qpos``.
    slide_act: ``(3,)`` int32 actuator ids of the wrist slides (x, y, z).
    slide_axes_world: ``(3, 3)`` columns: each slide's axis in the world frame
      (the Jacobian of p1 on the slides: they precede every hinge).
    hinge_act: ``(3,)`` int32 wrist hinge actuators (held at the plan's angles).
    finger_act: ``(F,)`` int32 finger flexion actuators.
    finger_curl_rad: ``(F,)`` their targets at γ = 0.
    slide_qpos_adr: ``(3,)`` int32 ``qpos`` addresses of the wrist slides.
  """

  anchor_chain: kinematics.Chain
  slide_act: jax.Array
  slide_axes_world: jax.Array
  hinge_act: jax.Array
  finger_act: jax.Array
  finger_curl_rad: jax.Array
  slide_qpos_adr: jax.Array


def hand_actuators(scene) -> HandActuators:
  """Look up the human hand's actuators in its scene (host side)."""
  m = scene.model

  def act(joint):
    name = scene.robot_prefix + joint
    a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
    if a < 0:
      raise KeyError(f"no actuator {name!r} in scene {scene.name!r}")
    return a

  d = mujoco.MjData(m)
  mujoco.mj_kinematics(m, d)
  mujoco.mj_comPos(m, d)
  axes = np.stack([d.xaxis[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, scene.robot_prefix + j)]
                   for j in _HAND_SLIDES], axis=1)
  chain = kinematics.chain_from_model(m, [scene.robot_prefix + k for k in ("kp00", "kp04", "kp08")])
  return HandActuators(
      anchor_chain=chain, slide_act=np.array([act(j) for j in _HAND_SLIDES], np.int32), slide_axes_world=axes,
      hinge_act=np.array([act(j) for j in _HAND_HINGES], np.int32),
      finger_act=np.array([act(j) for j in _HAND_CURL], np.int32),
      finger_curl_rad=np.array(list(_HAND_CURL.values())),
      slide_qpos_adr=np.array([scene.robot_joint_qpos_adr(j) for j in _HAND_SLIDES], np.int32))


def hand_anchors(acts: HandActuators, qpos: jax.Array) -> tuple[jax.Array, jax.Array]:
  """The human hand's ``p0 (3,)`` = kp00 and ``p1 (3,)`` = (kp04 + kp08) / 2 (world, m) from ``qpos (nq,)``.

  The paper's human anchors (:func:`ucag_jax.anchors.human_anchors`), by FK of the hand model.
  ``Env.observe`` cannot give them: the hand has no command slots, so its
  ``Obs.p0_world / p1_world`` come from FK at the chain's reference pose and
  stay at home whatever the hand does.
  """
  pos, _ = kinematics.fk(acts.anchor_chain, jnp.asarray(qpos)[acts.anchor_chain.qpos_adr])
  return pos[0], 0.5 * (pos[1] + pos[2])


def hand_ctrl(acts: HandActuators, script: Script, t: jax.Array, ctrl: jax.Array, p1_world: jax.Array,
              max_step_m: float = DEFAULT_MAX_STEP_M, hinge_rad: Sequence[float] = (0.0, 0.0, 0.0),
              qpos: jax.Array | None = None) -> jax.Array:
  """The human hand's new actuator targets ``(nu,)`` for step ``t`` (one environment).

  Args:
    ctrl: ``(nu,)`` targets in force (``EnvState.ctrl``).
    p1_world: ``(3,)`` the hand's grasp anchor now (:func:`hand_anchors`), or its
      wrist p0 for a script with ``track_p0``.
    hinge_rad: ``(3,)`` wrist hinge targets (the plan's ``hand_hinge_rad``), used
      when the script has no ``hinge_rad`` of its own.
    qpos: ``(nq,)`` model positions now; if given, the slide targets stay within
      :data:`MAX_SLIDE_LEAD_M` of the slides (a blocked hand does not wind its
      targets up and then jump when it comes free).
  """
  target, gamma = targets_at(script, t)
  phase = phase_at(script, t)
  dp_world = clipped_step(p1_world, target[0], step_limit_m(script, phase, max_step_m))
  d_slide = jnp.linalg.solve(jnp.asarray(acts.slide_axes_world, dp_world.dtype), dp_world)
  ctrl = jnp.asarray(ctrl)
  ctrl = ctrl.at[acts.slide_act].add(d_slide.astype(ctrl.dtype) * script.active[0])
  if qpos is not None:
    q = jnp.asarray(qpos)[acts.slide_qpos_adr].astype(ctrl.dtype)
    ctrl = ctrl.at[acts.slide_act].set(jnp.clip(ctrl[acts.slide_act], q - MAX_SLIDE_LEAD_M, q + MAX_SLIDE_LEAD_M))
  if script.hinge_rad is None:
    ctrl = ctrl.at[acts.hinge_act].set(jnp.asarray(hinge_rad, ctrl.dtype))
  else:  # rate-limited towards the phase's targets (a jump would swing p1 about the wrist)
    now = ctrl[acts.hinge_act]
    step = jnp.clip(jnp.asarray(script.hinge_rad[phase], ctrl.dtype) - now, -MAX_HINGE_STEP_RAD, MAX_HINGE_STEP_RAD)
    ctrl = ctrl.at[acts.hinge_act].set(now + step)
  curl = ((1.0 - gamma[0]) * acts.finger_curl_rad).astype(ctrl.dtype)
  if script.hinge_rad is not None:  # close and open at a bounded rate (a snap shoves the object away)
    now = ctrl[acts.finger_act]
    curl = now + jnp.clip(curl - now, -MAX_CURL_STEP_RAD, MAX_CURL_STEP_RAD)
  return ctrl.at[acts.finger_act].set(curl)


# ---- batched glue (host side) ---------------------------------------------------------------------


class Controller:
  """The scripted motion of a batch of environments of one :class:`~ucag_jax.sim.envs.Env`.

  >>> ctl = Controller(env)
  >>> state = env.reset_batch(keys); obs = env.observe(state)
  >>> scripts = ctl.scripts(state, obs)
  >>> for t in range(ctl.n_steps):
  ...   state = ctl.step(scripts, state, obs, t); obs = env.observe(state)

  Args:
    env: the environment (either backend).
    view: the camera whose frame robot motions are expressed in (0: main).
    max_step_m: per-step clip of the p1 displacement.
    plans: per manipulator; default ``PLANS[embodiment]``.
  """

  def __init__(self, env, view: int = 0, max_step_m: float = DEFAULT_MAX_STEP_M,
               plans: Sequence[ArmPlan] | None = None):
    self.env = env
    self.scene = env.scene
    self.plans = tuple(plans or PLANS[self.scene.embodiment])
    self.is_hand = self.scene.family == "human_hand"
    self.max_step_m = float(max_step_m)
    self.view = int(view)
    scene, plans_ = self.scene, self.plans
    self._make = jax.jit(jax.vmap(lambda p1, q: make_script(scene, p1, q, plans_)))
    if self.is_hand:
      acts = hand_actuators(self.scene)
      self._hand_anchors = jax.jit(jax.vmap(lambda q: hand_anchors(acts, q)))
      hinge = self.plans[0].hand_hinge_rad
      self._hand = jax.jit(jax.vmap(
          lambda s, t, c, p1, q: hand_ctrl(acts, s, t, c, p1, self.max_step_m, hinge, qpos=q),
          in_axes=(0, None, 0, 0, 0)))
    else:
      robot = env.robot
      frozen = frozen_slots(self.scene.embodiment)
      self._robot = jax.jit(jax.vmap(
          lambda s, t, o, u: robot_command(s, robot, t, o, u, self.view, self.max_step_m, frozen),
          in_axes=(0, None, 0, 0)))

  @property
  def n_steps(self) -> int:
    """Control steps the script lasts."""
    return int(sum(phase_steps(self.plans)))

  def anchors(self, state, obs) -> tuple[jax.Array, jax.Array]:
    """``p0_world, p1_world (B, 2, 3)``: ``Obs``'s for robots; for the human hand
    :func:`hand_anchors` from ``state.qpos`` (in both rows), since ``Obs``'s stay at home."""
    if not self.is_hand:
      return jnp.asarray(obs.p0_world), jnp.asarray(obs.p1_world)
    p0, p1 = self._hand_anchors(jnp.asarray(state.qpos))
    return jnp.stack([p0, p0], axis=1), jnp.stack([p1, p1], axis=1)

  def scripts(self, state, obs) -> Script:
    """The batch's :class:`Script` (leading B axis) from its state and observation now."""
    return self._make(self.anchors(state, obs)[1], jnp.asarray(state.qpos))

  def step(self, scripts: Script, state, obs, t: int):
    """One control step of every environment; returns the next ``EnvState``."""
    env = self.env
    B = np.shape(state.qpos)[0]
    t = jnp.asarray(t, jnp.int32)
    if self.is_hand:
      p0, p1 = self.anchors(state, obs)
      tracked = (p0 if scripts.track_p0 else p1)[:, 0]
      ctrl = self._hand(scripts, t, jnp.asarray(state.ctrl), tracked, jnp.asarray(state.qpos))
      ctrl = np.asarray(ctrl, np.float64) if env.backend == "c" else ctrl
      state = state.replace(ctrl=ctrl)
      zeros = np.zeros((B, layout.COMMAND_DIM))
      return env.step_batch(state, zeros, zeros.astype(bool))
    return env.step_batch(state, *self.command(scripts, state, obs, t))

  def command(self, scripts: Script, state, obs, t: int) -> tuple[np.ndarray, np.ndarray]:
    """The robots' command at control step ``t``: targets ``(B, 80)`` float64 and their mask ``(B, 80)``."""
    if self.is_hand:
      raise ValueError("the human hand has no command slots")
    cmd, mask = self._robot(scripts, jnp.asarray(t, jnp.int32), obs, targets_80(self.env, state.ctrl))
    return np.asarray(cmd, np.float64), np.asarray(mask)
