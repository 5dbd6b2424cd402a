"""Single-arm tasks (panda) and the human hand's: pick, place on a plate, push, stack, pick the bread.

Sides are the robot's (the human's) own: "left" is +y. ``pick_bread`` is
demonstrated only by the human hand and evaluated on robots
(:attr:`~.base.Task.demo_embodiments`).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax.sim.tasks import base
from ucag_jax.sim.tasks import predicates
from ucag_jax.sim.tasks import sampling
from ucag_jax.sim.tasks import success_states

CUBES = ("cube_red", "cube_green")
PLATES = ("plate_blue", "plate_yellow")
#: Embodiments whose demonstrations of the single-arm tasks exist.
DEMOS = ("panda", "human_hand")



def _single_arm_layout(key, st, push_cube: jax.Array | None = None) -> jax.Array:
  b = sampling.LayoutBuilder(st)
  for p in PLATES:
    b.on_table(p, "workspace", yaw=sampling.PLATE_YAW)
  b.on_table("bread", "workspace", yaw=(-np.pi / 2, np.pi / 2))
  for k, c in enumerate(CUBES):
    if push_cube is None:
      b.on_table(c, "workspace")
    else:  # the cube to push starts in the middle, clear of both target regions
      b.on_table(c, sampling.select((push_cube == k).astype(jnp.int32), [b.region("workspace"), b.region("centre")]))
  # Big objects first; for pushing, the cubes first (the pushed one's region is small).
  order = PLATES + ("bread",) + CUBES if push_cube is None else CUBES + PLATES + ("bread",)
  return b.sample(key, order)


@dataclasses.dataclass(frozen=True)
class PickCube(base.Task):
  """choice ``[cube]``."""

  def _choice(self, key):
    return jnp.array([jax.random.randint(key, (), 0, len(CUBES)), 0], jnp.int32)

  def _layout(self, key, st, choice):
    return _single_arm_layout(key, st)

  def words(self, choice):
    return {"colour": base.colour(CUBES[int(choice[0])])}

  def nouns(self):
    return ("cube",)

  def named_objects(self, choice):
    return (CUBES[int(choice[0])],)

  def _success(self, s, choice):
    held = jnp.stack([s.held_by(s.i(c), 0) for c in CUBES])
    return held[choice[0]]

  def _success_state(self, scene, qpos, choice):
    return success_states.lift_held(scene, qpos, CUBES[int(choice[0])], 0)


@dataclasses.dataclass(frozen=True)
class PlaceCubeOnPlate(base.Task):
  """choice ``[cube, plate]``."""

  def _choice(self, key):
    k1, k2 = jax.random.split(key)
    return jnp.array([jax.random.randint(k1, (), 0, len(CUBES)), jax.random.randint(k2, (), 0, len(PLATES))],
                     jnp.int32)

  def _layout(self, key, st, choice):
    return _single_arm_layout(key, st)

  def words(self, choice):
    return {"colour": base.colour(CUBES[int(choice[0])]), "plate_colour": base.colour(PLATES[int(choice[1])])}

  def nouns(self):
    return ("cube", "plate")

  def named_objects(self, choice):
    return (CUBES[int(choice[0])], PLATES[int(choice[1])])

  def _success(self, s, choice):
    return predicates.cube_on_plate(s, CUBES, PLATES, choice)

  def _success_state(self, scene, qpos, choice):
    return success_states.put_on(scene, qpos, CUBES[int(choice[0])], PLATES[int(choice[1])])


@dataclasses.dataclass(frozen=True)
class PushCube(base.Task):
  """choice ``[cube, side]``; success: the cube rests on the table inside that side's target region."""

  def _choice(self, key):
    k1, k2 = jax.random.split(key)
    return jnp.array([jax.random.randint(k1, (), 0, len(CUBES)), jax.random.randint(k2, (), 0, 2)], jnp.int32)

  def _layout(self, key, st, choice):
    return _single_arm_layout(key, st, push_cube=choice[0])

  def words(self, choice):
    return {"colour": base.colour(CUBES[int(choice[0])]), "side": base.SIDES[int(choice[1])]}

  def nouns(self):
    return ("cube",)

  def named_objects(self, choice):
    return (CUBES[int(choice[0])],)

  def _success(self, s, choice):
    ok = jnp.stack([jnp.stack([s.in_region(s.i(c), f"target_{side}") & s.on_table(s.i(c)) & s.resting(s.i(c))
                               for side in base.SIDES]) for c in CUBES])
    return ok[choice[0], choice[1]]

  def _success_state(self, scene, qpos, choice):
    cube = CUBES[int(choice[0])]
    lo, hi = scene.regions[f"target_{base.SIDES[int(choice[1])]}"]
    xy = 0.5 * (np.asarray(lo) + np.asarray(hi))
    p, q = success_states.pose(scene, qpos, cube)
    return success_states.set_pose(scene, qpos, cube, [xy[0], xy[1], p[2]], q)


@dataclasses.dataclass(frozen=True)
class StackCubes(base.Task):
  """choice ``[top cube, bottom cube]`` (distinct)."""

  def _choice(self, key):
    top = jax.random.randint(key, (), 0, len(CUBES))
    return jnp.array([top, (top + 1) % len(CUBES)], jnp.int32)

  def _layout(self, key, st, choice):
    return _single_arm_layout(key, st)

  def words(self, choice):
    return {"colour": base.colour(CUBES[int(choice[0])]), "colour2": base.colour(CUBES[int(choice[1])])}

  def nouns(self):
    return ("cube",)

  def named_objects(self, choice):
    return (CUBES[int(choice[0])], CUBES[int(choice[1])])

  def _success(self, s, choice):
    ok = jnp.stack([jnp.stack([s.on(s.i(a), s.i(b)) & s.on_table(s.i(b)) & s.resting(s.i(a)) if a != b
                               else jnp.asarray(False) for b in CUBES]) for a in CUBES])
    return ok[choice[0], choice[1]]

  def _success_state(self, scene, qpos, choice):
    return success_states.put_on(scene, qpos, CUBES[int(choice[0])], CUBES[int(choice[1])])


@dataclasses.dataclass(frozen=True)
class PickBread(base.Task):
  """No choices."""

  def _layout(self, key, st, choice):
    return _single_arm_layout(key, st)

  def nouns(self):
    return ("bread",)

  def named_objects(self, choice):
    return ("bread",)

  def _success(self, s, choice):
    return s.held_by(s.i("bread"), 0)

  def _success_state(self, scene, qpos, choice):
    return success_states.lift_held(scene, qpos, "bread", 0)


# ---- registry -------------------------------------------------------------------------------------------------

TASKS: tuple[base.Task, ...] = (
    PickCube(
        "pick_cube", "single_arm", "pick up the {colour} cube",
        ("pick up the {colour} cube", "lift the {colour} cube off the table", "grab the {colour} cube and raise it",
         "take the {colour} cube and lift it up", "pick the {colour} cube up"),
        ("could you raise the {colour} cube from the table", "get the {colour} cube up into the air",
         "hoist the {colour} cube"), DEMOS),
    PlaceCubeOnPlate(
        "place_cube_on_plate", "single_arm", "put the {colour} cube on the {plate_colour} plate",
        ("put the {colour} cube on the {plate_colour} plate", "place the {colour} cube onto the {plate_colour} plate",
         "move the {colour} cube to the {plate_colour} plate", "set the {colour} cube down on the {plate_colour} plate",
         "pick up the {colour} cube and put it on the {plate_colour} plate"),
        ("the {colour} cube belongs on the {plate_colour} plate",
         "transfer the {colour} cube over to the {plate_colour} plate",
         "drop the {colour} cube onto the {plate_colour} plate"), DEMOS),
    PushCube(
        "push_cube", "single_arm", "push the {colour} cube to the {side}",
        ("push the {colour} cube to the {side}", "slide the {colour} cube to the {side}",
         "shove the {colour} cube over to the {side} side", "nudge the {colour} cube toward the {side}",
         "move the {colour} cube to the {side} by pushing it"),
        ("push the {colour} cube over to the {side} side of the table",
         "the {colour} cube needs to go {side}, push it there", "sweep the {colour} cube to your {side}"), DEMOS),
    StackCubes(
        "stack_cubes", "single_arm", "stack the {colour} cube on the {colour2} cube",
        ("stack the {colour} cube on the {colour2} cube", "put the {colour} cube on top of the {colour2} cube",
         "place the {colour} cube onto the {colour2} cube",
         "pick up the {colour} cube and stack it on the {colour2} cube", "set the {colour} cube on the {colour2} cube"),
        ("build a tower with the {colour} cube over the {colour2} cube",
         "the {colour} cube goes on top of the {colour2} cube", "rest the {colour} cube on the {colour2} cube"),
        DEMOS),
    PickBread(
        "pick_bread", "single_arm", "pick up the bread",
        ("pick up the bread", "lift the bread off the table", "grab the bread", "take the bread and lift it",
         "pick the bread up"),
        ("raise the loaf of bread", "get the bread up off the table", "hold the bread up in the air"),
        ("human_hand",)),
)
for _t in TASKS:
  base.register(_t)
del _t
