"""Expert plans of the human hand (family ``human_hand``) on the single-arm tasks.

The plans move the wrist (``Script.track_p0``) and its hinges; the fingers
curl and open at a bounded rate (:mod:`ucag_jax.experts.hand`). Cubes are
caged palm down (finger tips hooked over the far side, the cube pulled back
against the thumb), the hand turned to whichever of the four
square-symmetric yaws keeps its pads off the neighbours; the loaf is taken
across its length; place = carry, lower, open, retreat; push = a loose fist
on its side, the back of the hand a flat paddle (for a left push the hand
turns 180 deg about the vertical: a right hand cannot lead with its back to
the left with the thumb up and the fingers forward). Offsets were found by
scanning grasps in C MuJoCo (see :class:`HandTuning`).

Curling the fingers moves p1 (the thumb-index midpoint) relative to the
wrist, hence the wrist targets. At zero wrist hinges the hand frame is the
world frame: fingers along +x, thumb towards +y, palm down; the z hinge
turns it about the vertical. Grasp: the palm 1.7 cm above the cube's top,
the cube's centre at ``grasp_offset`` in the hand frame (under the index /
middle fingers, inside the thumb); curling hooks the finger tips over the
far side and pulls the cube back against the thumb (found by a scan over
offsets: it lifts for +-1 cm of error and any cube yaw, and lets go cleanly
when the hand opens).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax import geometry
from ucag_jax.experts.plans._common import clearance_m, object_index, rest_z, square_yaw, up
from ucag_jax.experts.plans.single_arm import CUBES, PLATES
from ucag_jax.experts.registry import register
from ucag_jax.experts.script import Phase, chosen_object, object_pose, script_from_phases
from ucag_jax.sim import tasks


@dataclasses.dataclass(frozen=True)
class HandTuning:
  """The human hand plans' tuned constants (m, hand frame where it says so; steps at 20 Hz)."""

  grasp_offset: tuple = (0.12, 0.045, -0.05)  # cube centre in the hand frame at the grasp (scan: lifts for +-1 cm)
  above_m: float = 0.1  # approach height of the wrist above its grasp position
  lift_m: float = 0.15  # how far a pick lifts
  slow_m: float = 0.012  # wrist step clip while holding (m per step)
  close_steps: int = 16  # the curl moves at hand.MAX_CURL_STEP_RAD per step (1.4 rad at most)
  held_offset: tuple = (0.072, 0.051, -0.043)  # where a held cube sits in the hand frame (pick_cube rollouts: +-1 mm)
  release_shift: tuple = (0.01, -0.005, 0.0)  # opening shoves the released cube this far (stack_cubes: +-5 mm)
  bread_offset: tuple = (0.12, 0.04, -0.035)  # the loaf's centre in the hand frame, taken across its length (scan)
  push_x_m: float = 0.05  # cube centre along the paddle, from the wrist (along the fingers)
  push_z_m: float = 0.06  # wrist above the table top (the paddle's lower edge 1.5 cm above it)


TUNING = HandTuning()


def _cube_index(scene, choice):
  """Scene object index of cube ``CUBES[choice]`` (``choice`` may be traced)."""
  return object_index(scene, CUBES, choice)


def _rot_z(yaw):
  c, s = jnp.cos(yaw), jnp.sin(yaw)
  return jnp.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# Where the hand's colliding pads come down around a grasped cube, in the hand frame relative
# to the cube's centre (xy, m; from the model's FK): the open thumb's pad, which hangs beside
# the cube's near corner, and the arcs of the middle, ring and little finger pads through the
# curl (the index arc passes over the cube itself). A neighbouring object under one of them
# spoils the grasp.
_H_SWEEP_XY = np.array([[-0.033, 0.03], [-0.026, 0.036], [-0.039, 0.024],
                        [0.045, -0.041], [0.02, -0.041], [-0.01, -0.041], [-0.037, -0.041],
                        [0.035, -0.064], [0.01, -0.064], [-0.02, -0.062], [-0.043, -0.06],
                        [0.01, -0.088], [-0.007, -0.086], [-0.03, -0.083], [-0.048, -0.079],
                        [-0.037, -0.02]])
_H_PAD_RADIUS_M = 0.0095


def _cube_hand_yaw(scene, qpos, cube_index, cube_yaw):
  """Hand yaw for grasping a square cube: of the four ways the hand can face it (the cube's
  yaw folded into [-pi/4, pi/4), then +-90 and 180 deg), the one whose pads
  (:data:`_H_SWEEP_XY`) stay clear of the other objects; among those the least turn (a
  neighbour is harmless only in front of the fingers, so a close one decides)."""
  pos = scene.static.object_poses(qpos)[cube_index, :3]
  cands = geometry.wrap_angle(square_yaw(cube_yaw) + jnp.array([0.0, np.pi / 2, -np.pi / 2, np.pi]))  # hinge range

  def clearance(hand_yaw):
    pts = pos[:2, None] + _rot_z(hand_yaw)[:2, :2] @ jnp.asarray(_H_SWEEP_XY).T  # (2, N)
    return clearance_m(scene, qpos, cube_index, pts.T)

  score = jnp.minimum(jax.vmap(clearance)(cands), _H_PAD_RADIUS_M + 0.006) - jnp.array([0.0, 1e-3, 1e-3, 2e-3])
  return cands[jnp.argmax(score)]


def _hand_wrist_at(obj_pos, hand_yaw, offset):
  """Wrist position that puts ``obj_pos`` at ``offset`` in the hand frame turned by ``hand_yaw``."""
  return obj_pos - _rot_z(hand_yaw) @ jnp.asarray(offset, obj_pos.dtype)


def _hand_pick(t: HandTuning, obj_pos, hand_yaw):
  """above (turning to ``hand_yaw``), down, close: the wrist where it cages the cube at ``obj_pos``."""
  hinge = jnp.stack([jnp.zeros(()), jnp.zeros(()), hand_yaw])
  w = _hand_wrist_at(obj_pos, hand_yaw, np.asarray(t.grasp_offset))
  return [Phase(up(w, t.above_m), 1.0, 32, hinge_rad=hinge, name="above"),  # up to 3.1 rad of turn at 0.1 rad per step
          Phase(w, 1.0, 20, max_step_m=t.slow_m, hinge_rad=hinge, name="down"),
          Phase(w, 0.0, t.close_steps, hinge_rad=hinge, name="close")], w, hinge


@register("pick_cube", "human_hand", tuning=TUNING)
def hand_pick_cube(scene, task, params, p1_world, R_world, qpos, t: HandTuning):
  pos, yaw = chosen_object(scene, qpos, CUBES, params.choice[0])
  phases, w, hinge = _hand_pick(t, pos, _cube_hand_yaw(scene, qpos, _cube_index(scene, params.choice[0]), yaw))
  phases.append(Phase(up(w, t.lift_m), 0.0, 30, max_step_m=t.slow_m, hinge_rad=hinge, name="lift"))
  return script_from_phases(phases, track_p0=True)


def _hand_place(t: HandTuning, obj_target, hand_yaw, hinge, carry_z_m):
  """carry high, lower until the held object's centre is at ``obj_target`` (less the release
  shift), open, retreat."""
  w = _hand_wrist_at(obj_target, hand_yaw, np.asarray(t.held_offset) + np.asarray(t.release_shift))
  return [Phase(w.at[2].set(carry_z_m), 0.0, 30, max_step_m=t.slow_m, hinge_rad=hinge, name="carry"),
          Phase(w, 0.0, 20, max_step_m=0.008, hinge_rad=hinge, name="lower"),
          Phase(w, 1.0, t.close_steps, hinge_rad=hinge, name="release"),
          Phase(up(w, 0.1), 1.0, 20, hinge_rad=hinge, name="retreat")]


@register("place_cube_on_plate", "human_hand", tuning=TUNING)
def hand_place_cube_on_plate(scene, task, params, p1_world, R_world, qpos, t: HandTuning):
  st = scene.static
  pos, yaw = chosen_object(scene, qpos, CUBES, params.choice[0])
  plate, _ = chosen_object(scene, qpos, PLATES, params.choice[1])
  plate_top = plate[2] + st.obj_support_z[st.object_index(PLATES[0])]
  target = jnp.stack([plate[0], plate[1], rest_z(scene, CUBES[0], plate_top) + 0.008])
  hand_yaw = _cube_hand_yaw(scene, qpos, _cube_index(scene, params.choice[0]), yaw)
  phases, w, hinge = _hand_pick(t, pos, hand_yaw)
  phases.append(Phase(up(w, 0.1), 0.0, 15, max_step_m=t.slow_m, hinge_rad=hinge, name="lift"))
  # The carry height is for the wrist: the held cube hangs 6.6 cm below it.
  phases += _hand_place(t, target, hand_yaw, hinge, st.table_top_z + 0.2)
  return script_from_phases(phases, track_p0=True)


@register("stack_cubes", "human_hand", tuning=TUNING)
def hand_stack_cubes(scene, task, params, p1_world, R_world, qpos, t: HandTuning):
  st = scene.static
  top, yaw = chosen_object(scene, qpos, CUBES, params.choice[0])
  bottom, _ = chosen_object(scene, qpos, CUBES, params.choice[1])
  bottom_top = bottom[2] + st.obj_half[st.object_index(CUBES[0]), 2]
  target = jnp.stack([bottom[0], bottom[1], rest_z(scene, CUBES[0], bottom_top) + 0.008])
  hand_yaw = _cube_hand_yaw(scene, qpos, _cube_index(scene, params.choice[0]), yaw)
  phases, w, hinge = _hand_pick(t, top, hand_yaw)
  phases.append(Phase(up(w, 0.1), 0.0, 15, max_step_m=t.slow_m, hinge_rad=hinge, name="lift"))
  phases += _hand_place(t, target, hand_yaw, hinge, st.table_top_z + 0.22)
  return script_from_phases(phases, track_p0=True)


@register("pick_bread", "human_hand", tuning=TUNING)
def hand_pick_bread(scene, task, params, p1_world, R_world, qpos, t: HandTuning):
  pos, yaw = object_pose(scene, qpos, "bread")
  hand_yaw = (yaw + np.pi / 2 + np.pi / 2) % np.pi - np.pi / 2  # yaw + pi/2, folded into [-pi/2, pi/2)
  hinge = jnp.stack([jnp.zeros(()), jnp.zeros(()), hand_yaw])
  w = _hand_wrist_at(pos, hand_yaw, np.asarray(t.bread_offset))
  phases = [Phase(up(w, t.above_m), 1.0, 30, hinge_rad=hinge, name="above"),
            Phase(w, 1.0, 20, max_step_m=t.slow_m, hinge_rad=hinge, name="down"),
            Phase(w, 0.0, t.close_steps, hinge_rad=hinge, name="close"),
            Phase(up(w, t.lift_m), 0.0, 30, max_step_m=t.slow_m, hinge_rad=hinge, name="lift")]
  return script_from_phases(phases, track_p0=True)


# Pushing: a loose fist (fingers curled, out of the way) rolled onto its side, the back of
# the hand leading: a flat paddle (the palm box: 9.2 cm along the fingers, 8.2 cm high,
# 2.6 cm thick) just above the table. Right (-y): rolled +90 deg about x, fingers along +x,
# thumb up. Left (+y): the same posture mirrored by turning the hand 180 deg about the
# vertical first (a right hand cannot lead with its back to the left, thumb up, fingers
# forward): fingers towards the operator. The cube meets the paddle's middle.
_H_PUSH_HINGE = {"right": (np.pi / 2, 0.0, 0.0), "left": (-np.pi / 2, 0.0, np.pi)}
_H_PADDLE_HALF_M = 0.013  # half thickness of the palm box


@register("push_cube", "human_hand", tuning=TUNING)
def hand_push_cube(scene, task, params, p1_world, R_world, qpos, t: HandTuning):
  st = scene.static
  pos, yaw = chosen_object(scene, qpos, CUBES, params.choice[0])
  left = params.choice[1] == tasks.SIDES.index("left")
  side_y = jnp.where(left, 1.0, -1.0)
  half = st.obj_half[st.object_index(CUBES[0]), 0]
  regions = [st.region_index(f"target_{side}") for side in tasks.SIDES]
  lo, hi = jnp.asarray(st.region_lo)[jnp.asarray(regions)], jnp.asarray(st.region_hi)[jnp.asarray(regions)]
  goal_y = 0.5 * (lo[params.choice[1], 1] + hi[params.choice[1], 1])
  ext_y = half * (jnp.abs(jnp.cos(yaw)) + jnp.abs(jnp.sin(yaw)))
  x = pos[0] - jnp.where(left, -1.0, 1.0) * t.push_x_m  # the fingers point -x for a left push
  z = st.table_top_z + t.push_z_m
  start = jnp.stack([x, pos[1] - side_y * (ext_y + _H_PADDLE_HALF_M + 0.008), z])
  end = jnp.stack([x, goal_y - side_y * (half + _H_PADDLE_HALF_M), z])
  hinge = jnp.where(left, jnp.asarray(_H_PUSH_HINGE["left"]), jnp.asarray(_H_PUSH_HINGE["right"]))
  phases = [Phase(up(start, 0.12), 0.0, 35, hinge_rad=hinge, name="above"),  # 180 deg of turn at 0.1 rad per step
            Phase(start, 0.0, 20, max_step_m=0.015, hinge_rad=hinge, name="down"),
            Phase(end, 0.0, 40, max_step_m=0.01, hinge_rad=hinge, name="sweep"),
            Phase(up(end, 0.1), 0.0, 15, hinge_rad=hinge, name="up")]
  return script_from_phases(phases, track_p0=True)
