"""Expert plans of the panda (family ``single_arm``): pick, place, stack, push.

Registered with :func:`ucag_jax.experts.registry.register`; each returns the
:class:`~ucag_jax.experts.script.Script` of one environment. Heights are
world z (m); the table top is at ``scene.static.table_top_z``.

Top-down pinch grasps with the gripper's closing axis lined up with the
object (cubes: the pair of faces whose open fingers land clear of the
neighbours; the bread: across its short side); place = carry high, lower to
just above the resting height, open, retreat; push = fingers almost closed
side by side across the push, lowered just behind the cube, sweep sideways.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax import geometry
from ucag_jax.experts.plans._common import clearance_m, object_index, rest_z, square_yaw, up
from ucag_jax.experts.registry import register
from ucag_jax.experts.script import Phase, chosen_object, object_pose, script_from_phases, yaw_rad
from ucag_jax.sim import tasks

# The panda's approach axis (p0 -> p1) in every phase: straight down. At home it already is; from a
# random start pose (experts.run's start_noise_rad) the gripper comes upright before it reaches the
# object instead of keeping its start tilt (up to ~45 deg at 0.3 rad per joint: the grasp then misses).
_P_APPROACH = jnp.array([0.0, 0.0, -1.0])
# The task's choice indices refer to these (sim/tasks/single_arm.py defines their order).
CUBES = tasks.single_arm.CUBES
PLATES = tasks.single_arm.PLATES
SIDES_Y = (1.0, -1.0)  # "left" is +y, "right" is -y (tasks.SIDES order)


@dataclasses.dataclass(frozen=True)
class PandaTuning:
  """The panda plans' tuned constants (m; γ in [0, 1])."""

  above_m: float = 0.12  # approach height above the grasp point
  lift_m: float = 0.15  # how far a pick lifts
  slow_m: float = 0.012  # step clip while carrying / lowering a held object (m per step)
  push_gamma: float = 0.25  # finger opening while pushing: a 3 cm notch, narrower than a cube
  finger_m: float = 0.046  # open fingers' pads from p1 along the closing axis
  # Steps the gripper closes, still, before the lift: the fingers stop on a cube in ~5, and every
  # still frame after that looks alike but has another label (lift now / later), which the policy
  # averages into no lift (12 steps: 4/20 closed-loop picks, 6: 13/20; expert 40/40 at both).
  close_steps: int = 6
  # Steps a pick holds the object still at the lift's top, its plan's last phase. A demonstration ends
  # once the success check has held settle_steps steps in the last phase: with the lift last that
  # is ~5 steps after the object clears the check's 5 cm, so nothing labels the rest of the lift or
  # holding it, and closed-loop picks stalled under 5 cm or dropped the cube later
  # (experiments/results/grounded_policy_cpu.md section 10). With the hold last the demonstrations
  # label the whole lift and the hold.
  hold_steps: int = 10


TUNING = PandaTuning()


def _cube_index(scene, choice):
  """Scene object index of cube ``CUBES[choice]`` (``choice`` may be traced)."""
  return object_index(scene, CUBES, choice)


def _panda_pick(t: PandaTuning, pos, grasp_dz_m=0.0):
  """above (aligning yaw), down, close: p1 at the object's centre + ``grasp_dz_m``."""
  at = up(pos, grasp_dz_m)
  return [Phase(up(at, t.above_m), 1.0, 20, align=(True, False), name="above"),
          Phase(up(at, 0.03), 1.0, 10, align=(True, False), max_step_m=0.015, name="descend"),
          Phase(at, 1.0, 12, align=(True, False), max_step_m=0.006, name="approach"),  # slow near the object: no shove
          Phase(at, 0.0, t.close_steps, name="close")]


def _panda_lift_hold(t: PandaTuning, pos):
  """lift ``t.lift_m`` above ``pos``, then hold it there (the plan's last phase)."""
  top = up(pos, t.lift_m)
  return [Phase(top, 0.0, 30, max_step_m=t.slow_m, name="lift"), Phase(top, 0.0, t.hold_steps, name="hold")]


def _panda_place(t: PandaTuning, at_world, carry_z_m):
  """carry at ``carry_z_m``, lower to ``at_world``, open, retreat up."""
  above = at_world.at[2].set(carry_z_m)
  return [Phase(above, 0.0, 30, max_step_m=t.slow_m, name="carry"),
          Phase(at_world, 0.0, 20, max_step_m=0.008, name="lower"),
          Phase(at_world, 1.0, 10, name="release"),
          Phase(up(at_world, 0.1), 1.0, 20, name="retreat")]


def _yaws(yaw):
  return jnp.stack([yaw, yaw])


def _panda_cube_script(t: PandaTuning, phases, scene, qpos, cube_choice, R_world):
  """The script of a plan that grasps cube ``CUBES[cube_choice]``: the gripper closes across
  whichever pair of faces leaves its open fingers (4.6 cm either side of p1) clear of the
  other objects (a finger landing on a neighbour shoves it away); if both do, the pair that
  needs the smaller turn of the gripper from ``R_world (2, 3, 3)`` (large turns near the
  base push the wrist joints to their limits and tilt the gripper)."""
  i = _cube_index(scene, cube_choice)
  pose = scene.static.object_poses(qpos)[i]
  cands = square_yaw(yaw_rad(pose[3:7])) + jnp.array([0.0, np.pi / 2])
  now = geometry.safe_atan2(R_world[0, 1, 0], R_world[0, 0, 0])  # closing axis yaw
  turn = jnp.abs((cands - now + np.pi / 2) % np.pi - np.pi / 2)  # mod pi: either finger may lead

  def clearance(yaw):
    axis = jnp.stack([jnp.cos(yaw), jnp.sin(yaw)])
    return clearance_m(scene, qpos, i, jnp.stack([pose[:2] + t.finger_m * axis, pose[:2] - t.finger_m * axis]))

  score = jnp.minimum(jax.vmap(clearance)(cands), 0.02) - 1e-3 * turn
  yaw = cands[jnp.argmax(score)]
  return script_from_phases(phases, yaw_target_rad=_yaws(yaw), yaw_period_rad=(np.pi, np.pi),
                            approach_world=_P_APPROACH)


@register("pick_cube", "single_arm", tuning=TUNING)
def panda_pick_cube(scene, task, params, p1_world, R_world, qpos, t: PandaTuning):
  pos, _ = chosen_object(scene, qpos, CUBES, params.choice[0])
  phases = _panda_pick(t, pos) + _panda_lift_hold(t, pos)
  return _panda_cube_script(t, phases, scene, qpos, params.choice[0], R_world)


@register("pick_bread", "single_arm", tuning=TUNING)
def panda_pick_bread(scene, task, params, p1_world, R_world, qpos, t: PandaTuning):
  pos, yaw = object_pose(scene, qpos, "bread")
  phases = _panda_pick(t, pos) + _panda_lift_hold(t, pos)
  # Close across the loaf: the gripper's x axis along the bread's y axis (mod pi).
  return script_from_phases(phases, yaw_target_rad=_yaws(yaw + np.pi / 2), yaw_period_rad=(np.pi, np.pi),
                            approach_world=_P_APPROACH)


@register("place_cube_on_plate", "single_arm", tuning=TUNING)
def panda_place_cube_on_plate(scene, task, params, p1_world, R_world, qpos, t: PandaTuning):
  st = scene.static
  pos, _ = chosen_object(scene, qpos, CUBES, params.choice[0])
  plate, _ = chosen_object(scene, qpos, PLATES, params.choice[1])
  plate_top = plate[2] + st.obj_support_z[st.object_index(PLATES[0])]
  at = jnp.stack([plate[0], plate[1], rest_z(scene, CUBES[0], plate_top) + 0.008])
  phases = (_panda_pick(t, pos) + [Phase(up(pos, 0.1), 0.0, 15, max_step_m=t.slow_m, name="lift")]
            + _panda_place(t, at, st.table_top_z + 0.15))
  return _panda_cube_script(t, phases, scene, qpos, params.choice[0], R_world)


@register("stack_cubes", "single_arm", tuning=TUNING)
def panda_stack_cubes(scene, task, params, p1_world, R_world, qpos, t: PandaTuning):
  st = scene.static
  top, _ = chosen_object(scene, qpos, CUBES, params.choice[0])
  bottom, _ = chosen_object(scene, qpos, CUBES, params.choice[1])
  bottom_top = bottom[2] + st.obj_half[st.object_index(CUBES[0]), 2]
  at = jnp.stack([bottom[0], bottom[1], rest_z(scene, CUBES[0], bottom_top) + 0.008])
  phases = (_panda_pick(t, top) + [Phase(up(top, 0.1), 0.0, 15, max_step_m=t.slow_m, name="lift")]
            + _panda_place(t, at, st.table_top_z + 0.17))
  return _panda_cube_script(t, phases, scene, qpos, params.choice[0], R_world)


@register("push_cube", "single_arm", tuning=TUNING)
def panda_push_cube(scene, task, params, p1_world, R_world, qpos, t: PandaTuning):
  st = scene.static
  pos, yaw = chosen_object(scene, qpos, CUBES, params.choice[0])
  side_y = jnp.asarray(SIDES_Y)[params.choice[1]]
  half = st.obj_half[st.object_index(CUBES[0]), 0]
  regions = [st.region_index(f"target_{side}") for side in tasks.SIDES]
  lo, hi = jnp.asarray(st.region_lo)[jnp.asarray(regions)], jnp.asarray(st.region_hi)[jnp.asarray(regions)]
  goal_y = 0.5 * (lo[params.choice[1], 1] + hi[params.choice[1], 1])
  z = st.table_top_z + 0.015
  # Come down just behind the cube (its yawed footprint's half width along y, plus the fingers'
  # half width and 6 mm): layouts keep only 1 cm between objects, so farther back there may
  # be another object under the fingers.
  ext_y = half * (jnp.abs(jnp.cos(yaw)) + jnp.abs(jnp.sin(yaw)))
  start = jnp.stack([pos[0], pos[1] - side_y * (ext_y + 0.016), z])
  # p1 (between the closed fingertips) stops so that the cube's centre reaches goal_y.
  end = jnp.stack([pos[0], goal_y - side_y * (half + 0.012), z])
  g = t.push_gamma
  phases = [Phase(up(start, 0.1), g, 20, align=(True, False), name="above"),
            Phase(start, g, 15, align=(True, False), max_step_m=0.015, name="down"),
            Phase(end, g, 40, align=(True, False), max_step_m=0.01, name="sweep"),
            Phase(up(end, 0.1), g, 15, name="up")]
  # Sweep with both fingers side by side across the push (closing axis along world x), a
  # little open: the cube's near face (or corner) sits in the notch between them and is
  # pushed without turning away.
  return script_from_phases(phases, yaw_target_rad=_yaws(jnp.asarray(0.0)), yaw_period_rad=(np.pi, np.pi),
                            approach_world=_P_APPROACH)


