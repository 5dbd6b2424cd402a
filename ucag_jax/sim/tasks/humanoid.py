"""Humanoid tasks (gr1): tray to plate, lift an object, an object in the box, hand an object over.

Sides are the robot's own: "left" is +y.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax.sim.tasks import base
from ucag_jax.sim.tasks import sampling
from ucag_jax.sim.tasks import success_states

OBJECTS = ("bread", "carton")
WORDS = {"bread": "bread", "carton": "milk carton"}
BREAD_YAW = (-0.2, 0.2)  # long axis along x: the hands (palms facing +-y) close across it


# GR1's hands reach across to about y = +-0.05 only (shoulder-roll limits; palms facing each
# other): an object the hand on the plate's side takes off the tray must lie on that half of it.
_HU_TRAY_SHIFT_M = 0.09  # tray_to_plate: the tray's centre this far towards the plate (world y)
_HU_TRAY_BACK_M = 0.04  # tray_to_plate: and this far back towards the robot (world -x)
_HU_PLATE_SHIFT_M = 0.055  # tray_to_plate: the plate this far further out (clear of the shifted tray)
_HU_ON_TRAY_X_M = (-0.01, 0.01)  # tray_to_plate: the object's centre along the tray's body x, towards the plate


# handover_object: the tray this far back (world +x), clear of the midline spot (its front edge at
# x ~0.20: the loaf, turned ~50 deg in the giver's hand, is set down at x = 0.115 and reaches to ~0.17).
_HU_HANDOVER_TRAY_BACK_M = 0.13
_HU_HANDOVER_OTHER_Y_M = (0.15, 0.2)  # handover_object: |y| of the object not handed over (receiver's side)


_HU_BOX_BACK_M = 0.03  # object_in_box: the box this far back (world +x), clear of the front row


def _humanoid_layout(key, st, plate_side: jax.Array, obj0_side: jax.Array,
                     on_tray: jax.Array | None = None, handover: jax.Array | None = None,
                     box_along_x: bool = False) -> jax.Array:
  """Tray in the middle; plate on ``plate_side`` (0 left), box opposite; the two objects in
  the front row, the first (bread) on ``obj0_side``, except object ``on_tray`` (if given),
  which starts on the tray: then the tray is :data:`_HU_TRAY_SHIFT_M` towards the plate and
  the object lies on the tray's plate half with its long axis along world x (the way the
  bread lies in the front row), within reach of the hand on the plate's side. With
  ``handover`` (the object handed over, traced), the middle of the table in front of the tray
  is kept clear for the set-down: the tray :data:`_HU_HANDOVER_TRAY_BACK_M` further back, the
  other object at the far end of its side's front row. ``box_along_x`` (static): the box's long
  side along world x (the way the loaf lies: it fits in along it with 2.5 cm to spare at each end,
  across it only 0.5 cm), :data:`_HU_BOX_BACK_M` further back."""
  b = sampling.LayoutBuilder(st)
  sides = [b.region("left"), b.region("right")]
  plate_region = sampling.select(plate_side, sides)
  if on_tray is None:
    lo, hi = b.region("centre")
    back = jnp.array([_HU_HANDOVER_TRAY_BACK_M if handover is not None else 0.0, 0.0], jnp.float32)
    b.on_table("tray", (lo + back, hi + back), yaw=(np.pi / 2 - 0.05, np.pi / 2 + 0.05))
  else:
    lo, hi = b.region("centre")
    toward_y = jnp.where(plate_side == 0, 1.0, -1.0) * jnp.array([0.0, 1.0], jnp.float32)
    shift = _HU_TRAY_SHIFT_M * toward_y - jnp.array([_HU_TRAY_BACK_M, 0.0], jnp.float32)
    b.on_table("tray", (lo + shift, hi + shift), yaw=(np.pi / 2 - 0.05, np.pi / 2 + 0.05))
    plate_region = tuple(r + _HU_PLATE_SHIFT_M * toward_y for r in plate_region)
  b.on_table("plate", plate_region, yaw=sampling.PLATE_YAW)
  if box_along_x:
    back = jnp.array([_HU_BOX_BACK_M, 0.0], jnp.float32)
    box_lo, box_hi = sampling.select(1 - plate_side, sides)
    b.on_table("box", (box_lo + back, box_hi + back), yaw=(-0.1, 0.1))
  else:
    b.on_table("box", sampling.select(1 - plate_side, sides), yaw=(np.pi / 2 - 0.1, np.pi / 2 + 0.1))
  front = [b.region("front_left"), b.region("front_right")]
  if handover is None:
    b.on_table("bread", sampling.select(obj0_side, front), yaw=BREAD_YAW)
    b.on_table("carton", sampling.select(1 - obj0_side, front))
  else:
    (xl, _), (xh, _) = b.region("front_left")
    y0, y1 = _HU_HANDOVER_OTHER_Y_M
    far = [(jnp.array([xl, y0], jnp.float32), jnp.array([xh, y1], jnp.float32)),
           (jnp.array([xl, -y1], jnp.float32), jnp.array([xh, -y0], jnp.float32))]
    for k, (obj, side) in enumerate((("bread", obj0_side), ("carton", 1 - obj0_side))):
      near_lo, near_hi = sampling.select(side, front)
      far_lo, far_hi = sampling.select(side, far)
      given = handover == k
      kw = {"yaw": BREAD_YAW} if obj == "bread" else {}
      b.on_table(obj, (jnp.where(given, near_lo, far_lo), jnp.where(given, near_hi, far_hi)), **kw)
  support = None
  if on_tray is not None:
    # The chosen object rests on the tray instead, turned -90 deg to it (the tray lies across,
    # yaw ~pi/2: the object's long axis then runs along world x), on the plate's half of it
    # (the tray's body +x is world +y, the left).
    tray = st.object_index("tray")
    inner = np.asarray(st.obj_inner_half[tray])
    toward = jnp.where(plate_side == 0, 1.0, -1.0)
    support = {}
    for obj in OBJECTS:
      i = st.object_index(obj)
      room_y = max(float(inner[1] - st.obj_half[i, 0]) - 0.003, 0.0)  # the object's x along the tray's y
      x0, x1 = toward * _HU_ON_TRAY_X_M[0], toward * _HU_ON_TRAY_X_M[1]
      support[i] = (jnp.stack([jnp.minimum(x0, x1), jnp.asarray(-room_y, jnp.float32)]),
                    jnp.stack([jnp.maximum(x0, x1), jnp.asarray(room_y, jnp.float32)]),
                    (-np.pi / 2 - 0.05, -np.pi / 2 + 0.05))
  return b.sample(key, ("tray", "plate", "box") + OBJECTS, tray_choice=(on_tray, support))


@dataclasses.dataclass(frozen=True)
class TrayToPlate(base.Task):
  """choice ``[object, plate side]``; the hand on the plate's side does it."""

  def _choice(self, key):
    k1, k2 = jax.random.split(key)
    return jnp.array([jax.random.randint(k1, (), 0, 2), jax.random.randint(k2, (), 0, 2)], jnp.int32)

  def _layout(self, key, st, choice):
    # The object left in the front row lies on the far side from the plate, clear of the tray.
    _, k = jax.random.split(key)
    front_side = jnp.where(choice[0] == 0, choice[1], 1 - choice[1])  # the bread's side: the other object's
    return _humanoid_layout(k, st, choice[1], front_side.astype(jnp.int32), on_tray=choice[0])

  def words(self, choice):
    return {"object": WORDS[OBJECTS[int(choice[0])]]}

  def nouns(self):
    return ("tray", "plate")

  def named_objects(self, choice):
    return (OBJECTS[int(choice[0])], "plate")

  def _success(self, s, choice):
    ok = jnp.stack([s.on(s.i(o), s.i("plate")) & s.resting(s.i(o)) for o in OBJECTS])
    return ok[choice[0]]

  def _success_state(self, scene, qpos, choice):
    return success_states.put_on(scene, qpos, OBJECTS[int(choice[0])], "plate")


def _front_choice(key):
  k1, k2 = jax.random.split(key)
  return jnp.array([jax.random.randint(k1, (), 0, 2), jax.random.randint(k2, (), 0, 2)], jnp.int32)


def _obj0_side(choice):
  """Side of the bread such that object ``choice[0]`` is on side ``choice[1]``."""
  return sampling.side_of_first(choice[0], choice[1])


@dataclasses.dataclass(frozen=True)
class LiftObject(base.Task):
  """choice ``[object, side it starts on]``; success: held by either hand."""

  def _choice(self, key):
    return _front_choice(key)

  def _layout(self, key, st, choice):
    k_plate, k = jax.random.split(key)
    return _humanoid_layout(k, st, jax.random.randint(k_plate, (), 0, 2), _obj0_side(choice))

  def words(self, choice):
    return {"object": WORDS[OBJECTS[int(choice[0])]]}

  def named_objects(self, choice):
    return (OBJECTS[int(choice[0])],)

  def _success(self, s, choice):
    ok = jnp.stack([s.held_by(s.i(o), 0) | s.held_by(s.i(o), 1) for o in OBJECTS])
    return ok[choice[0]]

  def _success_state(self, scene, qpos, choice):
    obj = OBJECTS[int(choice[0])]
    return success_states.lift_held(scene, qpos, obj, success_states.hand_of_side(scene, qpos, obj))


@dataclasses.dataclass(frozen=True)
class ObjectInBox(base.Task):
  """choice ``[object, side it starts on]``; the box is on that side too."""

  def _choice(self, key):
    return _front_choice(key)

  def _layout(self, key, st, choice):
    # The box on the object's side (the plate opposite): one hand reaches both.
    _, k = jax.random.split(key)
    return _humanoid_layout(k, st, 1 - choice[1], _obj0_side(choice), box_along_x=True)

  def words(self, choice):
    return {"object": WORDS[OBJECTS[int(choice[0])]]}

  def nouns(self):
    return ("box",)

  def named_objects(self, choice):
    return (OBJECTS[int(choice[0])], "box")

  def _success(self, s, choice):
    ok = jnp.stack([s.inside(s.i(o), s.i("box")) & s.resting(s.i(o)) for o in OBJECTS])
    return ok[choice[0]]

  def _success_state(self, scene, qpos, choice):
    return success_states.put_on(scene, qpos, OBJECTS[int(choice[0])], "box")


@dataclasses.dataclass(frozen=True)
class HandoverObject(base.Task):
  """choice ``[object, giving side]``; the object starts on the giver's side; success:
  held by the other hand, released by the giver."""

  def _choice(self, key):
    return _front_choice(key)

  def _layout(self, key, st, choice):
    k_plate, k = jax.random.split(key)
    return _humanoid_layout(k, st, jax.random.randint(k_plate, (), 0, 2), _obj0_side(choice), handover=choice[0])

  def words(self, choice):
    side = base.SIDES[int(choice[1])]
    return {"object": WORDS[OBJECTS[int(choice[0])]], "side": side, "other": base.OTHER_SIDE[side]}

  def nouns(self):
    return ("hand",)

  def named_objects(self, choice):
    return (OBJECTS[int(choice[0])],)

  def _success(self, s, choice):
    ok = jnp.stack([jnp.stack([s.held_by(s.i(o), 1 - g) & s.released_by(s.i(o), g) for g in (0, 1)])
                    for o in OBJECTS])
    return ok[choice[0], choice[1]]

  def _success_state(self, scene, qpos, choice):
    return success_states.lift_held(scene, qpos, OBJECTS[int(choice[0])], 1 - int(choice[1]))


# ---- registry -------------------------------------------------------------------------------------------------

TASKS: tuple[base.Task, ...] = (
    TrayToPlate(
        "tray_to_plate", "humanoid", "take the {object} from the tray and place it on the plate",
        ("take the {object} from the tray and place it on the plate", "move the {object} from the tray to the plate",
         "pick the {object} off the tray and put it on the plate",
         "transfer the {object} from the tray onto the plate", "lift the {object} from the tray and set it on the plate"),
        ("the {object} should go from the tray to the plate",
         "grab the {object} on the tray and drop it onto the plate",
         "relocate the {object} from the tray to the plate"), ("gr1",)),
    LiftObject(
        "lift_object", "humanoid", "lift the {object}",
        ("lift the {object}", "pick up the {object}", "raise the {object} off the table", "grab the {object} and lift it",
         "hold the {object} up"),
        ("get the {object} up into the air", "take hold of the {object} and raise it", "the {object}: lift it up"),
        ("gr1",)),
    ObjectInBox(
        "object_in_box", "humanoid", "place the {object} in the box",
        ("place the {object} in the box", "put the {object} into the box", "drop the {object} inside the box",
         "move the {object} into the box", "pick up the {object} and put it in the box"),
        ("the {object} goes in the box", "pack the {object} into the box", "stow the {object} in the box"), ("gr1",)),
    HandoverObject(
        "handover_object", "humanoid", "hand the {object} from the {side} hand to the {other} hand",
        ("hand the {object} from the {side} hand to the {other} hand",
         "pass the {object} from your {side} hand to your {other} hand",
         "pick up the {object} with the {side} hand and give it to the {other} hand",
         "transfer the {object} from the {side} hand to the {other} hand",
         "move the {object} over from the {side} hand into the {other} hand"),
        ("swap the {object} into the {other} hand, starting with the {side} hand",
         "the {side} hand should give the {object} to the {other} hand",
         "{side} hand to {other} hand: the {object}"), ("gr1",)),
)
for _t in TASKS:
  base.register(_t)
del _t
