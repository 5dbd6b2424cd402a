"""Expert plans of the single-arm tasks: the panda (family ``single_arm``) and the human hand.

Registered with :func:`ucag_jax.data.experts.register`; each returns the
:class:`~ucag_jax.sim.scripted.Script` of one environment (see
:mod:`ucag_jax.data.experts` for the signature). Heights are world z (m);
the table top is at ``scene.static.table_top_z``.

Panda: top-down pinch grasps with the gripper's closing axis lined up with
the object (cubes: the pair of faces whose open fingers land clear of the
neighbours; the bread: across its short side); place = carry high, lower to
just above the resting height, open, retreat; push = fingers almost closed
side by side across the push, lowered just behind the cube, sweep sideways.

Human hand: the plans move the wrist (``Script.track_p0``) and its hinges; the
fingers curl and open at a bounded rate. Cubes are caged palm down (finger
tips hooked over the far side, the cube pulled back against the thumb), the
hand turned to whichever of the four square-symmetric yaws keeps its pads off
the neighbours; the loaf is taken across its length; place = carry, lower,
open, retreat; push = a loose fist on its side, the back of the hand a flat
paddle (for a left push the hand turns 180 deg about the vertical: a right
hand cannot lead with its back to the left with the thumb up and the fingers
forward). Offsets were found by scanning grasps in C MuJoCo (see the
constants).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax import geometry
from ucag_jax.data import experts
from ucag_jax.data.experts import Phase
from ucag_jax.sim import scripted
from ucag_jax.sim import tasks

_UP = jnp.array([0.0, 0.0, 1.0])
# The panda's approach axis (p0 -> p1) in every phase: straight down. At home it already is; from a
# random start pose (experts.run's start_noise_rad) the gripper comes upright before it reaches the
# object instead of keeping its start tilt (up to ~45 deg at 0.3 rad per joint: the grasp then misses).
_P_APPROACH = jnp.array([0.0, 0.0, -1.0])
# The task's choice indices refer to these (tasks.py defines their order).
_CUBES = tasks._SA_CUBES
_PLATES = tasks._SA_PLATES
_SIDES_Y = (1.0, -1.0)  # "left" is +y, "right" is -y (tasks.SIDES order)


def _up(p, dz_m):
  return p + dz_m * _UP


# ---- clearance to the other objects (choosing among symmetric grasps) ---------------------------------------


def _box_distance_xy(p_xy, centre_xy, yaw, half_xy):
  """Distance (m) from a point to a yawed rectangle in the plane (0 inside). ``p_xy (2,)``."""
  c, s = jnp.cos(yaw), jnp.sin(yaw)
  d = p_xy - centre_xy
  local = jnp.stack([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
  out = jnp.maximum(jnp.abs(local) - half_xy, 0.0)
  return jnp.sqrt(jnp.sum(out * out) + 1e-12)  # eps: finite gradient inside


def _clearance_m(scene, qpos, skip_index, points_xy):
  """``()`` smallest xy distance (m) from ``points_xy (N, 2)`` to the footprint of any object
  but ``skip_index`` (the one being grasped; may be traced)."""
  st = scene.static
  poses = st.object_poses(qpos)  # (O, 7)
  yaws = jax.vmap(scripted._yaw_rad)(poses[:, 3:7])
  half = jnp.asarray(st.obj_half)[:, :2]
  d = jax.vmap(lambda p: jax.vmap(lambda c, y, h: _box_distance_xy(p, c, y, h))(poses[:, :2], yaws, half))(points_xy)
  others = jnp.arange(len(st.object_names)) != skip_index
  return jnp.min(jnp.where(others[None], d, jnp.inf))


def _cube_index(scene, choice):
  """Scene object index of cube ``_CUBES[choice]`` (``choice`` may be traced)."""
  return jnp.asarray([scene.static.object_index(c) for c in _CUBES])[choice]


def _square_yaw(yaw):
  """A square object's yaw folded into [-pi/4, pi/4) (the least turn)."""
  return (yaw + jnp.pi / 4) % (jnp.pi / 2) - jnp.pi / 4


# ---- panda -------------------------------------------------------------------------------------------------

_P_ABOVE_M = 0.12  # approach height above the grasp point
_P_LIFT_M = 0.15
_P_SLOW_M = 0.012  # step clip while carrying / lowering a held object (m per step)
_P_PUSH_GAMMA = 0.25  # finger opening while pushing: a 3 cm notch, narrower than a cube
_P_FINGER_M = 0.046  # open fingers' pads from p1 along the closing axis


def _panda_pick(pos, grasp_dz_m=0.0):
  """above (aligning yaw), down, close: p1 at the object's centre + ``grasp_dz_m``."""
  at = _up(pos, grasp_dz_m)
  return [Phase(_up(at, _P_ABOVE_M), 1.0, 20, align=(True, False)),
          Phase(_up(at, 0.03), 1.0, 10, align=(True, False), max_step_m=0.015),
          Phase(at, 1.0, 12, align=(True, False), max_step_m=0.006),  # slow near the object: no shove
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


def _panda_cube_script(phases, scene, qpos, cube_choice, R_world):
  """The script of a plan that grasps cube ``_CUBES[cube_choice]``: the gripper closes across
  whichever pair of faces leaves its open fingers (4.6 cm either side of p1) clear of the
  other objects (a finger landing on a neighbour shoves it away); if both do, the pair that
  needs the smaller turn of the gripper from ``R_world (2, 3, 3)`` (large turns near the
  base push the wrist joints to their limits and tilt the gripper)."""
  i = _cube_index(scene, cube_choice)
  pose = scene.static.object_poses(qpos)[i]
  cands = _square_yaw(scripted._yaw_rad(pose[3:7])) + jnp.array([0.0, np.pi / 2])
  now = geometry.safe_atan2(R_world[0, 1, 0], R_world[0, 0, 0])  # closing axis yaw
  turn = jnp.abs((cands - now + np.pi / 2) % np.pi - np.pi / 2)  # mod pi: either finger may lead

  def clearance(yaw):
    axis = jnp.stack([jnp.cos(yaw), jnp.sin(yaw)])
    return _clearance_m(scene, qpos, i, jnp.stack([pose[:2] + _P_FINGER_M * axis, pose[:2] - _P_FINGER_M * axis]))

  score = jnp.minimum(jax.vmap(clearance)(cands), 0.02) - 1e-3 * turn
  yaw = cands[jnp.argmax(score)]
  return experts.script_from_phases(phases, yaw_target_rad=_yaws(yaw), yaw_period_rad=(np.pi, np.pi),
                                    approach_world=_P_APPROACH)


@experts.register("pick_cube", "single_arm")
def panda_pick_cube(scene, task, params, p1_world, R_world, qpos):
  pos, _ = experts.chosen_object(scene, qpos, _CUBES, params.choice[0])
  phases = _panda_pick(pos) + [Phase(_up(pos, _P_LIFT_M), 0.0, 30, max_step_m=_P_SLOW_M)]
  return _panda_cube_script(phases, scene, qpos, params.choice[0], R_world)


@experts.register("pick_bread", "single_arm")
def panda_pick_bread(scene, task, params, p1_world, R_world, qpos):
  pos, yaw = experts.object_pose(scene, qpos, "bread")
  phases = _panda_pick(pos) + [Phase(_up(pos, _P_LIFT_M), 0.0, 30, max_step_m=_P_SLOW_M)]
  # Close across the loaf: the gripper's x axis along the bread's y axis (mod pi).
  return experts.script_from_phases(phases, yaw_target_rad=_yaws(yaw + np.pi / 2), yaw_period_rad=(np.pi, np.pi),
                                    approach_world=_P_APPROACH)


def _rest_z(scene, obj: str, support_top_z):
  return support_top_z + scene.static.obj_half[scene.static.object_index(obj), 2]


@experts.register("place_cube_on_plate", "single_arm")
def panda_place_cube_on_plate(scene, task, params, p1_world, R_world, qpos):
  st = scene.static
  pos, _ = experts.chosen_object(scene, qpos, _CUBES, params.choice[0])
  plate, _ = experts.chosen_object(scene, qpos, _PLATES, params.choice[1])
  plate_top = plate[2] + st.obj_support_z[st.object_index(_PLATES[0])]
  at = jnp.stack([plate[0], plate[1], _rest_z(scene, _CUBES[0], plate_top) + 0.008])
  phases = (_panda_pick(pos) + [Phase(_up(pos, 0.1), 0.0, 15, max_step_m=_P_SLOW_M)]
            + _panda_place(at, st.table_top_z + 0.15))
  return _panda_cube_script(phases, scene, qpos, params.choice[0], R_world)


@experts.register("stack_cubes", "single_arm")
def panda_stack_cubes(scene, task, params, p1_world, R_world, qpos):
  st = scene.static
  top, _ = experts.chosen_object(scene, qpos, _CUBES, params.choice[0])
  bottom, _ = experts.chosen_object(scene, qpos, _CUBES, params.choice[1])
  bottom_top = bottom[2] + st.obj_half[st.object_index(_CUBES[0]), 2]
  at = jnp.stack([bottom[0], bottom[1], _rest_z(scene, _CUBES[0], bottom_top) + 0.008])
  phases = (_panda_pick(top) + [Phase(_up(top, 0.1), 0.0, 15, max_step_m=_P_SLOW_M)]
            + _panda_place(at, st.table_top_z + 0.17))
  return _panda_cube_script(phases, scene, qpos, params.choice[0], R_world)


@experts.register("push_cube", "single_arm")
def panda_push_cube(scene, task, params, p1_world, R_world, qpos):
  st = scene.static
  pos, yaw = experts.chosen_object(scene, qpos, _CUBES, params.choice[0])
  side_y = jnp.asarray(_SIDES_Y)[params.choice[1]]
  half = st.obj_half[st.object_index(_CUBES[0]), 0]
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
  g = _P_PUSH_GAMMA
  phases = [Phase(_up(start, 0.1), g, 20, align=(True, False)),
            Phase(start, g, 15, align=(True, False), max_step_m=0.015),
            Phase(end, g, 40, align=(True, False), max_step_m=0.01),
            Phase(_up(end, 0.1), g, 15)]
  # Sweep with both fingers side by side across the push (closing axis along world x), a
  # little open: the cube's near face (or corner) sits in the notch between them and is
  # pushed without turning away.
  return experts.script_from_phases(phases, yaw_target_rad=_yaws(jnp.asarray(0.0)), yaw_period_rad=(np.pi, np.pi),
                                    approach_world=_P_APPROACH)


# ---- human hand ----------------------------------------------------------------------------------------------
# The hand's plans move the wrist (p0, ``track_p0``): curling the fingers moves p1 (the
# thumb-index midpoint) relative to the wrist. At zero wrist hinges the hand frame is the
# world frame: fingers along +x, thumb towards +y, palm down; the z hinge turns it about the
# vertical. Grasp: the palm 1.7 cm above the cube's top, the cube's centre at
# (0.12, 0.045, -0.05) m in the hand frame (under the index / middle fingers, inside the
# thumb); curling hooks the finger tips over the far side and pulls the cube back against
# the thumb (found by a scan over offsets: it lifts for +-1 cm of error and any cube yaw,
# and lets go cleanly when the hand opens).

_H_GRASP_OFFSET = np.array([0.12, 0.045, -0.05])  # object centre in the hand frame at the grasp
_H_ABOVE_M = 0.1
_H_LIFT_M = 0.15
_H_SLOW_M = 0.012
_H_CLOSE_STEPS = 16  # the curl moves at scripted.MAX_CURL_STEP_RAD per step (1.4 rad at most)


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
  cands = geometry.wrap_angle(_square_yaw(cube_yaw) + jnp.array([0.0, np.pi / 2, -np.pi / 2, np.pi]))  # hinge range

  def clearance(hand_yaw):
    pts = pos[:2, None] + _rot_z(hand_yaw)[:2, :2] @ jnp.asarray(_H_SWEEP_XY).T  # (2, N)
    return _clearance_m(scene, qpos, cube_index, pts.T)

  score = jnp.minimum(jax.vmap(clearance)(cands), _H_PAD_RADIUS_M + 0.006) - jnp.array([0.0, 1e-3, 1e-3, 2e-3])
  return cands[jnp.argmax(score)]


def _hand_wrist_at(obj_pos, hand_yaw, offset=_H_GRASP_OFFSET):
  """Wrist position that puts ``obj_pos`` at ``offset`` in the hand frame turned by ``hand_yaw``."""
  return obj_pos - _rot_z(hand_yaw) @ jnp.asarray(offset, obj_pos.dtype)


def _hand_pick(obj_pos, hand_yaw):
  hinge = jnp.stack([jnp.zeros(()), jnp.zeros(()), hand_yaw])
  w = _hand_wrist_at(obj_pos, hand_yaw)
  return [Phase(_up(w, _H_ABOVE_M), 1.0, 32, hinge_rad=hinge),  # up to 3.1 rad of turn at 0.1 rad per step
          Phase(w, 1.0, 20, max_step_m=_H_SLOW_M, hinge_rad=hinge),
          Phase(w, 0.0, _H_CLOSE_STEPS, hinge_rad=hinge)], w, hinge


@experts.register("pick_cube", "human_hand")
def hand_pick_cube(scene, task, params, p1_world, R_world, qpos):
  pos, yaw = experts.chosen_object(scene, qpos, _CUBES, params.choice[0])
  phases, w, hinge = _hand_pick(pos, _cube_hand_yaw(scene, qpos, _cube_index(scene, params.choice[0]), yaw))
  phases.append(Phase(_up(w, _H_LIFT_M), 0.0, 30, max_step_m=_H_SLOW_M, hinge_rad=hinge))
  return experts.script_from_phases(phases, track_p0=True)


# Where a cube sits in the hand frame once held (the curl pulls it back under the palm;
# measured over pick_cube rollouts: +-1 mm).
_H_HELD_OFFSET = np.array([0.072, 0.051, -0.043])


# Opening the hand shoves the released cube this far (hand frame, m; measured over stack_cubes
# rollouts, +-5 mm): the place aims that much short.
_H_RELEASE_SHIFT = np.array([0.01, -0.005, 0.0])


def _hand_place(obj_target, hand_yaw, hinge, carry_z_m):
  """carry high, lower until the held object's centre is at ``obj_target`` (less the release
  shift), open, retreat."""
  w = _hand_wrist_at(obj_target, hand_yaw, _H_HELD_OFFSET + _H_RELEASE_SHIFT)
  return [Phase(w.at[2].set(carry_z_m), 0.0, 30, max_step_m=_H_SLOW_M, hinge_rad=hinge),
          Phase(w, 0.0, 20, max_step_m=0.008, hinge_rad=hinge),
          Phase(w, 1.0, _H_CLOSE_STEPS, hinge_rad=hinge),
          Phase(_up(w, 0.1), 1.0, 20, hinge_rad=hinge)]


@experts.register("place_cube_on_plate", "human_hand")
def hand_place_cube_on_plate(scene, task, params, p1_world, R_world, qpos):
  st = scene.static
  pos, yaw = experts.chosen_object(scene, qpos, _CUBES, params.choice[0])
  plate, _ = experts.chosen_object(scene, qpos, _PLATES, params.choice[1])
  plate_top = plate[2] + st.obj_support_z[st.object_index(_PLATES[0])]
  target = jnp.stack([plate[0], plate[1], _rest_z(scene, _CUBES[0], plate_top) + 0.008])
  hand_yaw = _cube_hand_yaw(scene, qpos, _cube_index(scene, params.choice[0]), yaw)
  phases, w, hinge = _hand_pick(pos, hand_yaw)
  phases.append(Phase(_up(w, 0.1), 0.0, 15, max_step_m=_H_SLOW_M, hinge_rad=hinge))
  # The carry height is for the wrist: the held cube hangs 6.6 cm below it.
  phases += _hand_place(target, hand_yaw, hinge, st.table_top_z + 0.2)
  return experts.script_from_phases(phases, track_p0=True)


@experts.register("stack_cubes", "human_hand")
def hand_stack_cubes(scene, task, params, p1_world, R_world, qpos):
  st = scene.static
  top, yaw = experts.chosen_object(scene, qpos, _CUBES, params.choice[0])
  bottom, _ = experts.chosen_object(scene, qpos, _CUBES, params.choice[1])
  bottom_top = bottom[2] + st.obj_half[st.object_index(_CUBES[0]), 2]
  target = jnp.stack([bottom[0], bottom[1], _rest_z(scene, _CUBES[0], bottom_top) + 0.008])
  hand_yaw = _cube_hand_yaw(scene, qpos, _cube_index(scene, params.choice[0]), yaw)
  phases, w, hinge = _hand_pick(top, hand_yaw)
  phases.append(Phase(_up(w, 0.1), 0.0, 15, max_step_m=_H_SLOW_M, hinge_rad=hinge))
  phases += _hand_place(target, hand_yaw, hinge, st.table_top_z + 0.22)
  return experts.script_from_phases(phases, track_p0=True)


# The loaf is taken across its length: its long axis along the hand's y (thumb to pinky),
# the loaf's centre at this point of the hand frame (scan as for the cube).
_H_BREAD_OFFSET = np.array([0.12, 0.04, -0.035])


@experts.register("pick_bread", "human_hand")
def hand_pick_bread(scene, task, params, p1_world, R_world, qpos):
  pos, yaw = experts.object_pose(scene, qpos, "bread")
  hand_yaw = (yaw + np.pi / 2 + np.pi / 2) % np.pi - np.pi / 2  # yaw + pi/2, folded into [-pi/2, pi/2)
  hinge = jnp.stack([jnp.zeros(()), jnp.zeros(()), hand_yaw])
  w = _hand_wrist_at(pos, hand_yaw, _H_BREAD_OFFSET)
  phases = [Phase(_up(w, _H_ABOVE_M), 1.0, 30, hinge_rad=hinge),
            Phase(w, 1.0, 20, max_step_m=_H_SLOW_M, hinge_rad=hinge),
            Phase(w, 0.0, _H_CLOSE_STEPS, hinge_rad=hinge),
            Phase(_up(w, _H_LIFT_M), 0.0, 30, max_step_m=_H_SLOW_M, hinge_rad=hinge)]
  return experts.script_from_phases(phases, track_p0=True)


# Pushing: a loose fist (fingers curled, out of the way) rolled onto its side, the back of
# the hand leading: a flat paddle (the palm box: 9.2 cm along the fingers, 8.2 cm high,
# 2.6 cm thick) just above the table. Right (-y): rolled +90 deg about x, fingers along +x,
# thumb up. Left (+y): the same posture mirrored by turning the hand 180 deg about the
# vertical first (a right hand cannot lead with its back to the left, thumb up, fingers
# forward): fingers towards the operator. The cube meets the paddle's middle.
_H_PUSH_HINGE = {"right": (np.pi / 2, 0.0, 0.0), "left": (-np.pi / 2, 0.0, np.pi)}
_H_PADDLE_HALF_M = 0.013  # half thickness of the palm box
_H_PUSH_X_M = 0.05  # cube centre along the paddle, from the wrist (along the fingers)
_H_PUSH_Z_M = 0.06  # wrist above the table top (the paddle's lower edge 1.5 cm above it)


@experts.register("push_cube", "human_hand")
def hand_push_cube(scene, task, params, p1_world, R_world, qpos):
  st = scene.static
  pos, yaw = experts.chosen_object(scene, qpos, _CUBES, params.choice[0])
  left = params.choice[1] == tasks.SIDES.index("left")
  side_y = jnp.where(left, 1.0, -1.0)
  half = st.obj_half[st.object_index(_CUBES[0]), 0]
  regions = [st.region_index(f"target_{side}") for side in tasks.SIDES]
  lo, hi = jnp.asarray(st.region_lo)[jnp.asarray(regions)], jnp.asarray(st.region_hi)[jnp.asarray(regions)]
  goal_y = 0.5 * (lo[params.choice[1], 1] + hi[params.choice[1], 1])
  ext_y = half * (jnp.abs(jnp.cos(yaw)) + jnp.abs(jnp.sin(yaw)))
  x = pos[0] - jnp.where(left, -1.0, 1.0) * _H_PUSH_X_M  # the fingers point -x for a left push
  z = st.table_top_z + _H_PUSH_Z_M
  start = jnp.stack([x, pos[1] - side_y * (ext_y + _H_PADDLE_HALF_M + 0.008), z])
  end = jnp.stack([x, goal_y - side_y * (half + _H_PADDLE_HALF_M), z])
  hinge = jnp.where(left, jnp.asarray(_H_PUSH_HINGE["left"]), jnp.asarray(_H_PUSH_HINGE["right"]))
  phases = [Phase(_up(start, 0.12), 0.0, 35, hinge_rad=hinge),  # 180 deg of turn at 0.1 rad per step
            Phase(start, 0.0, 20, max_step_m=0.015, hinge_rad=hinge),
            Phase(end, 0.0, 40, max_step_m=0.01, hinge_rad=hinge),
            Phase(_up(end, 0.1), 0.0, 15, hinge_rad=hinge)]
  return experts.script_from_phases(phases, track_p0=True)
