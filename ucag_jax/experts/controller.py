"""The robots' controller: one environment's command for one control step of a :class:`~ucag_jax.experts.script.Script`.

Every control step the controller moves p1 by ``gain * (target - p1)``,
clipped to the phase's ``max_step_m`` (default 2 cm, i.e. 0.4 m/s at 20 Hz):

* **robots** (panda, aloha, arx, gr1) — a resolved-rate controller built only
  from the library. The step's world displacement ``Δp_world`` is expressed in
  the main camera's frame, ``Δp_cam = R_world_camᵀ Δp_world`` (view 0 of
  :class:`~ucag_jax.sim.envs.Obs`), and written as a one-step motion chunk
  ``g (1, 30)`` with the same ``Δp`` for p0 and p1 (a pure translation: the
  wrist keeps its orientation, unless the script turns it), ``Δψ`` and γ.
  ``ucag_jax.translate`` maps it to joint commands with that camera's
  ``T_base_cam`` and the anchor Jacobian ``J`` from ``Env.observe`` (so
  ``translate`` sees exactly what a camera-centric policy would give it). The
  joint reference ``state`` passed to ``translate`` is the *current joint
  targets* (``EnvState.ctrl`` in the 80-d layout), so ``u_t = u_{t-1} + Δu_t``
  integrates: position actuators that lag under gravity still converge on the
  Cartesian target.
* **human hand** — it has no command slots (``Env`` maps none to actuators),
  so :func:`ucag_jax.experts.hand.hand_ctrl` writes ``EnvState.ctrl``
  directly with the same step rule (:func:`clipped_step`);
  :class:`ucag_jax.experts.rollout.Controller` then steps the env with an
  empty command mask, which keeps ``ctrl`` as written.

Shapes: B batch, P phases, nu actuators.
"""

from __future__ import annotations

from typing import Sequence

import jax
import jax.numpy as jnp

from ucag_jax import geometry
from ucag_jax import layout
from ucag_jax import translation
from ucag_jax.experts.script import DEFAULT_MAX_STEP_M, Script, phase_at, targets_at

DEFAULT_GAIN = 0.5  # fraction of the remaining error commanded per step (damps actuator lag)
MAX_YAW_STEP_RAD = 0.15  # per control step
MAX_TILT_STEP_RAD = 0.1  # per control step, approach axis turning towards Script.approach_world

def frozen_slots(embodiment: str) -> tuple[int, ...]:
  """Command slots of the joints the scripted motion leaves alone: the robot's
  ``SceneSpec.frozen_joints`` (registered with it; e.g. GR1's waist roll, see
  ``embodiments/builtin.py``)."""
  from ucag_jax import embodiments
  emb = embodiments.get(embodiment)
  slot_of = {j: s for s, j in emb.command_joints().items()}
  return tuple(slot_of[j] for j in (emb.scene.frozen_joints if emb.scene is not None else ()))


# ---- steps towards the targets -----------------------------------------------------------------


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
