"""Expert plans of the single-arm tasks: the panda (family ``single_arm``) and the human hand.

Registered with :func:`ucag_jax.data.experts.register`; each returns the
:class:`~ucag_jax.sim.scripted.Script` of one environment (see
:mod:`ucag_jax.data.experts` for the signature). Heights are world z (m);
the table top is at ``scene.static.table_top_z``.

Panda: top-down pinch grasps with the gripper's closing axis lined up with
the object (cubes: either face, mod 90 deg; the bread: across its short side),
place = carry high, lower to just above the resting height, open, retreat;
push = close the gripper, lower it beside the cube and sweep it sideways.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ucag_jax.data import experts
from ucag_jax.data.experts import Phase
from ucag_jax.sim import tasks

_UP = jnp.array([0.0, 0.0, 1.0])
# The task's choice indices refer to these (tasks.py defines their order).
_CUBES = tasks._SA_CUBES
_PLATES = tasks._SA_PLATES
_SIDES_Y = (1.0, -1.0)  # "left" is +y, "right" is -y (tasks.SIDES order)


def _up(p, dz_m):
  return p + dz_m * _UP


# ---- panda -------------------------------------------------------------------------------------------------

_P_ABOVE_M = 0.12  # approach height above the grasp point
_P_LIFT_M = 0.15
_P_SLOW_M = 0.012  # step clip while carrying / lowering a held object (m per step)


def _panda_pick(pos, grasp_dz_m=0.0):
  """above (aligning yaw), down, close: p1 at the object's centre + ``grasp_dz_m``."""
  at = _up(pos, grasp_dz_m)
  return [Phase(_up(at, _P_ABOVE_M), 1.0, 20, align=(True, False)),
          Phase(at, 1.0, 18, align=(True, False), max_step_m=0.015),
          Phase(at, 0.0, 12)]


def _panda_place(at_world, carry_z_m):
  """carry at ``carry_z_m``, lower to ``at_world``, open, retreat up."""
  above = at_world.at[2].set(carry_z_m)
  return [Phase(above, 0.0, 30, max_step_m=_P_SLOW_M),
          Phase(at_world, 0.0, 20, max_step_m=0.008),
          Phase(at_world, 1.0, 10),
          Phase(_up(at_world, 0.1), 1.0, 20)]


def _yaws(yaw):
  return jnp.stack([yaw, yaw])


@experts.register("pick_cube", "single_arm")
def panda_pick_cube(scene, task, params, p1_world, R_world, qpos):
  pos, yaw = experts.chosen_object(scene, qpos, _CUBES, params.choice[0])
  phases = _panda_pick(pos) + [Phase(_up(pos, _P_LIFT_M), 0.0, 30, max_step_m=_P_SLOW_M)]
  return experts.script_from_phases(phases, yaw_target_rad=_yaws(yaw))


@experts.register("pick_bread", "single_arm")
def panda_pick_bread(scene, task, params, p1_world, R_world, qpos):
  pos, yaw = experts.object_pose(scene, qpos, "bread")
  phases = _panda_pick(pos) + [Phase(_up(pos, _P_LIFT_M), 0.0, 30, max_step_m=_P_SLOW_M)]
  # Close across the loaf: the gripper's x axis along the bread's y axis (mod pi).
  return experts.script_from_phases(phases, yaw_target_rad=_yaws(yaw + np.pi / 2), yaw_period_rad=(np.pi, np.pi))


def _rest_z(scene, obj: str, support_top_z):
  return support_top_z + scene.static.obj_half[scene.static.object_index(obj), 2]


@experts.register("place_cube_on_plate", "single_arm")
def panda_place_cube_on_plate(scene, task, params, p1_world, R_world, qpos):
  st = scene.static
  pos, yaw = experts.chosen_object(scene, qpos, _CUBES, params.choice[0])
  plate, _ = experts.chosen_object(scene, qpos, _PLATES, params.choice[1])
  plate_top = plate[2] + st.obj_support_z[st.object_index(_PLATES[0])]
  at = jnp.stack([plate[0], plate[1], _rest_z(scene, _CUBES[0], plate_top) + 0.008])
  phases = (_panda_pick(pos) + [Phase(_up(pos, 0.1), 0.0, 15, max_step_m=_P_SLOW_M)]
            + _panda_place(at, st.table_top_z + 0.15))
  return experts.script_from_phases(phases, yaw_target_rad=_yaws(yaw))


@experts.register("stack_cubes", "single_arm")
def panda_stack_cubes(scene, task, params, p1_world, R_world, qpos):
  st = scene.static
  top, yaw = experts.chosen_object(scene, qpos, _CUBES, params.choice[0])
  bottom, _ = experts.chosen_object(scene, qpos, _CUBES, params.choice[1])
  bottom_top = bottom[2] + st.obj_half[st.object_index(_CUBES[0]), 2]
  at = jnp.stack([bottom[0], bottom[1], _rest_z(scene, _CUBES[0], bottom_top) + 0.008])
  phases = (_panda_pick(top) + [Phase(_up(top, 0.1), 0.0, 15, max_step_m=_P_SLOW_M)]
            + _panda_place(at, st.table_top_z + 0.17))
  return experts.script_from_phases(phases, yaw_target_rad=_yaws(yaw))


@experts.register("push_cube", "single_arm")
def panda_push_cube(scene, task, params, p1_world, R_world, qpos):
  st = scene.static
  pos, yaw = experts.chosen_object(scene, qpos, _CUBES, params.choice[0])
  side_y = jnp.asarray(_SIDES_Y)[params.choice[1]]
  half = st.obj_half[st.object_index(_CUBES[0]), 0]
  lo = st.region_lo[jnp.asarray([st.region_index("target_left"), st.region_index("target_right")])]
  hi = st.region_hi[jnp.asarray([st.region_index("target_left"), st.region_index("target_right")])]
  goal_y = 0.5 * (lo[params.choice[1], 1] + hi[params.choice[1], 1])
  z = st.table_top_z + 0.015
  start = jnp.stack([pos[0], pos[1] - side_y * 0.07, z])
  # p1 (between the closed fingertips) stops so that the cube's centre reaches goal_y.
  end = jnp.stack([pos[0], goal_y - side_y * (half + 0.012), z])
  phases = [Phase(_up(start, 0.1), 0.0, 20, align=(True, False)),
            Phase(start, 0.0, 15, align=(True, False), max_step_m=0.015),
            Phase(end, 0.0, 40, max_step_m=0.01),
            Phase(_up(end, 0.1), 0.0, 15)]
  # Sweep with the closed fingers' flat side: closing axis along the push (y).
  return experts.script_from_phases(phases, yaw_target_rad=_yaws(jnp.asarray(np.pi / 2)),
                                    yaw_period_rad=(np.pi, np.pi))
