"""The demo motion of each embodiment (the rollout viewer's and a smoke test's): pick-and-lift or push.

Per embodiment (:data:`PLANS`): the single arm and the bimanual robots pick a
cube each and lift it (above → down → close → lift); the humanoid's right
hand picks the carton and lifts it while its left hand holds still; the human
hand rolls its wrist 90 degrees and sweeps a cube sideways with the back of
the hand. Nothing guarantees success; the motions are meant to visibly move
an object. The task experts are :mod:`ucag_jax.experts.plans`.

Shapes: B batch, P phases (4), O objects.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax import geometry
from ucag_jax.experts import rollout
from ucag_jax.experts.script import Script, yaw_rad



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
      poses.append((pose[:3], yaw_rad(pose[3:7])))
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


class DemoMotion:
  """The demo motion of a batch of environments of one :class:`~ucag_jax.sim.envs.Env`.

  >>> demo = DemoMotion(env)
  >>> state = env.reset_batch(keys); obs = env.observe(state)
  >>> scripts = demo.scripts(state, obs)
  >>> for t in range(demo.n_steps):
  ...   state = demo.step(scripts, state, obs, t); obs = env.observe(state)

  Args:
    env: the environment (either backend).
    view: the camera whose frame robot motions are expressed in (0: main).
    plans: per manipulator; default ``PLANS[embodiment]``.
  """

  def __init__(self, env, view: int = 0, plans: Sequence[ArmPlan] | None = None):
    self.env = env
    self.plans = tuple(plans or PLANS[env.scene.embodiment])
    self.controller = rollout.Controller(env, view=view, hand_hinge_rad=self.plans[0].hand_hinge_rad)
    scene, plans_ = env.scene, self.plans
    self._make = jax.jit(jax.vmap(lambda p1, q: make_script(scene, p1, q, plans_)))

  @property
  def n_steps(self) -> int:
    """Control steps the motion lasts."""
    return int(sum(phase_steps(self.plans)))

  def anchors(self, state, obs) -> tuple[jax.Array, jax.Array]:
    """``p0_world, p1_world (B, 2, 3)`` (:meth:`ucag_jax.experts.rollout.Controller.anchors`)."""
    return self.controller.anchors(state, obs)

  def scripts(self, state, obs) -> Script:
    """The batch's :class:`~ucag_jax.experts.script.Script` (leading B axis) from its state and observation now."""
    return self._make(self.anchors(state, obs)[1], jnp.asarray(state.qpos))

  def step(self, scripts: Script, state, obs, t: int):
    """One control step of every environment; returns the next ``EnvState``."""
    return self.controller.step(scripts, state, obs, t)
