"""Bimanual tasks (aloha, arx): hand over a block, lift the tray, a cube to the plate on its side, both cubes in the box.

Sides are the rig's: "left" is the -x arm.
"""

from __future__ import annotations

import dataclasses

import jax
import mujoco
import jax.numpy as jnp
import numpy as np

from ucag_jax.sim.tasks import base
from ucag_jax.sim.tasks import predicates
from ucag_jax.sim.tasks import sampling
from ucag_jax.sim.tasks import success_states

CUBES = ("cube_red", "cube_blue")
PLATES = ("plate_left", "plate_right")  # by side


def _bimanual_layout(key, st, cube_side: jax.Array) -> jax.Array:
  """``cube_side``: traced 0/1, the side (0 left) of the first cube; the other cube goes opposite."""
  k_swap, k_place = jax.random.split(key)
  b = sampling.LayoutBuilder(st)
  tray_back = jax.random.bernoulli(k_swap).astype(jnp.int32)
  front, back = b.region("centre_front"), b.region("centre_back")
  b.on_table("tray", sampling.select(tray_back, [front, back]), yaw=(-0.1, 0.1))
  b.on_table("box", sampling.select(1 - tray_back, [front, back]), yaw=(-0.15, 0.15))
  b.on_table("plate_left", "left_plate", yaw=sampling.PLATE_YAW)
  b.on_table("plate_right", "right_plate", yaw=sampling.PLATE_YAW)
  sides = [b.region("left"), b.region("right")]
  b.on_table(CUBES[0], sampling.select(cube_side, sides))
  b.on_table(CUBES[1], sampling.select(1 - cube_side, sides))
  return b.sample(k_place, ("tray", "box") + PLATES + CUBES)


@dataclasses.dataclass(frozen=True)
class HandoverBlock(base.Task):
  """choice ``[cube]``; the block starts on the left; success: held by the right gripper only."""

  def _choice(self, key):
    return jnp.array([jax.random.randint(key, (), 0, len(CUBES)), 0], jnp.int32)

  def _layout(self, key, st, choice):
    return _bimanual_layout(key, st, sampling.side_of_first(choice[0], jnp.int32(0)))

  def words(self, choice):
    return {"colour": base.colour(CUBES[int(choice[0])])}

  def nouns(self):
    return ("block",)

  def named_objects(self, choice):
    return (CUBES[int(choice[0])],)

  def _success(self, s, choice):
    ok = jnp.stack([s.held_by(s.i(c), 1) & s.released_by(s.i(c), 0) for c in CUBES])
    return ok[choice[0]]

  def _success_state(self, scene, qpos, choice):
    return success_states.lift_held(scene, qpos, CUBES[int(choice[0])], 1)


@dataclasses.dataclass(frozen=True)
class LiftTray(base.Task):
  """No choices; success: the tray lifted, level, each gripper at the handle on its side."""

  def _choice(self, key):
    return jnp.array([jax.random.randint(key, (), 0, 2), 0], jnp.int32)  # slot 0: side of the red cube

  def _layout(self, key, st, choice):
    return _bimanual_layout(key, st, choice[0])

  def nouns(self):
    return ("tray",)

  def named_objects(self, choice):
    return ("tray",)

  def _success(self, s, choice):
    t = s.i("tray")
    return (s.lifted(t) & s.level(t) & s.near_grasp(s.handle(t, 0), 0, predicates.HANDLE_DIST_M)
            & s.near_grasp(s.handle(t, 1), 1, predicates.HANDLE_DIST_M))

  def _success_state(self, scene, qpos, choice):
    st = scene.static
    t = st.object_index("tray")
    p, q = success_states.pose(scene, qpos, "tray")
    p = p + np.array([0.0, 0.0, success_states.LIFTED_STATE_M])
    qpos = success_states.set_pose(scene, qpos, "tray", p, q)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, q)
    handles = [p + R.reshape(3, 3) @ np.asarray(st.obj_handles[t, k]) for k in range(2)]
    return success_states.reach(scene, qpos, {0: handles[0], 1: handles[1]})


@dataclasses.dataclass(frozen=True)
class PlaceCubeSidePlate(base.Task):
  """choice ``[cube, side]``; the cube starts on that side; success: on that side's plate.

  That the arm on that side did it is what the instruction asks; the state
  check cannot see which arm moved the cube.
  """

  def _choice(self, key):
    k1, k2 = jax.random.split(key)
    return jnp.array([jax.random.randint(k1, (), 0, len(CUBES)), jax.random.randint(k2, (), 0, 2)], jnp.int32)

  def _layout(self, key, st, choice):
    return _bimanual_layout(key, st, sampling.side_of_first(choice[0], choice[1]))

  def words(self, choice):
    return {"colour": base.colour(CUBES[int(choice[0])]), "side": base.SIDES[int(choice[1])]}

  def nouns(self):
    return ("cube", "plate")

  def named_objects(self, choice):
    return (CUBES[int(choice[0])], PLATES[int(choice[1])])

  def _success(self, s, choice):
    return predicates.cube_on_plate(s, CUBES, PLATES, choice)

  def _success_state(self, scene, qpos, choice):
    return success_states.put_on(scene, qpos, CUBES[int(choice[0])], PLATES[int(choice[1])])


@dataclasses.dataclass(frozen=True)
class CubesInBox(base.Task):
  """No choices (slot 0: side of the red cube); success: both cubes inside the box."""

  def _choice(self, key):
    return jnp.array([jax.random.randint(key, (), 0, 2), 0], jnp.int32)

  def _layout(self, key, st, choice):
    return _bimanual_layout(key, st, choice[0])

  def nouns(self):
    return ("cubes", "box")

  def named_objects(self, choice):
    return CUBES + ("box",)

  def _success(self, s, choice):
    return jnp.all(jnp.stack([s.inside(s.i(c), s.i("box")) & s.resting(s.i(c)) for c in CUBES]))

  def _success_state(self, scene, qpos, choice):
    qpos = success_states.put_on(scene, qpos, CUBES[0], "box", (-0.04, 0.0))
    return success_states.put_on(scene, qpos, CUBES[1], "box", (0.04, 0.0))


# ---- registry -------------------------------------------------------------------------------------------------

TASKS: tuple[base.Task, ...] = (
    HandoverBlock(
        "handover_block", "bimanual", "hand the {colour} block from the left arm to the right arm",
        ("hand the {colour} block from the left arm to the right arm",
         "pass the {colour} block from the left gripper to the right gripper",
         "pick up the {colour} block with the left arm and give it to the right arm",
         "transfer the {colour} block from left to right", "hand over the {colour} block to the right arm"),
        ("move the {colour} block across, left gripper to right gripper",
         "the left arm should give the {colour} block to the right arm",
         "swap the {colour} block over from the left gripper into the right one"), ("aloha",)),
    LiftTray(
        "lift_tray", "bimanual", "lift the tray with both arms",
        ("lift the tray with both arms", "raise the tray using both grippers", "pick up the tray with two arms",
         "grab both handles of the tray and lift it", "use both arms to lift the tray"),
        ("hold the tray up with both grippers", "carry the tray up off the table with both arms",
         "both arms together: lift the tray"), ("aloha",)),
    PlaceCubeSidePlate(
        "place_cube_side_plate", "bimanual", "place the {colour} cube on the {side} plate with the {side} arm",
        ("place the {colour} cube on the {side} plate with the {side} arm",
         "use the {side} arm to put the {colour} cube on the {side} plate",
         "with the {side} gripper, move the {colour} cube onto the {side} plate",
         "put the {colour} cube on the {side} plate using the {side} arm",
         "the {side} arm places the {colour} cube on the {side} plate"),
        ("set the {colour} cube onto the plate on the {side}, using the arm on that side",
         "grab the {colour} cube with the {side} arm and drop it on the {side} plate",
         "{side} arm: {colour} cube to the {side} plate"), ("aloha",)),
    CubesInBox(
        "cubes_in_box", "bimanual", "put both cubes in the box",
        ("put both cubes in the box", "place the two cubes into the box", "drop both cubes inside the box",
         "move both cubes into the box", "put the red and the blue cubes in the box"),
        ("pack both cubes into the box", "the two cubes go in the box", "get both cubes inside the box"),
        ("aloha",)),
)
for _t in TASKS:
  base.register(_t)
del _t
