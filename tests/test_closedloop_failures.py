"""``experiments/closedloop_failures.py``'s sorting of episodes into outcomes, on hand-made traces (no physics)."""

import pathlib
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "experiments"))
import closedloop_failures as cf  # noqa: E402

REST = np.array([0.02, 0.02])  # two cubes resting with their centres 2 cm above the table


def _episode(T=20, grasp_to=None, lift=None, lift_obj=0, close_at=None):
  """One episode: the grasp point moves from far away to ``grasp_to`` (object index) by step 5, object
  ``lift_obj`` rises by ``lift`` m from step 10, the hand closes at ``close_at``."""
  obj = np.zeros((T + 1, 2, 3))
  obj[:, 0] = (0.0, 0.0, 0.02)
  obj[:, 1] = (0.2, 0.0, 0.02)
  grasp = np.tile(np.array([0.5, 0.5, 0.3]), (T + 1, 1))
  if grasp_to is not None:
    grasp[5:] = obj[5:, grasp_to]
  if lift:
    obj[10:, lift_obj, 2] += lift
    if grasp_to == lift_obj:
      grasp[10:, 2] += lift
  hand = np.full(T + 1, 0.04)
  if close_at is not None:
    hand[close_at:] = 0.01
  return obj, grasp, hand


def _trace(episodes, ever, final):
  obj, grasp, hand = (np.stack(x, 1) for x in zip(*episodes))
  return dict(obj=obj, grasp=grasp, hand=hand, ever=np.array(ever), final=np.array(final))


def test_each_outcome_is_named_from_the_trace():
  eps = [
      _episode(grasp_to=0, lift=0.1, close_at=8),  # succeeded, still holds
      _episode(grasp_to=0, lift=0.1, close_at=8),  # succeeded, then dropped
      _episode(grasp_to=1, lift=0.1, lift_obj=1, close_at=8),  # lifted the other cube
      _episode(),  # never came near anything
      _episode(grasp_to=0, close_at=8),  # closed at the cube, it never rose
      _episode(grasp_to=0),  # at the cube, open all along
      _episode(grasp_to=0, lift=0.03, close_at=8),  # rose 3 cm: under LIFT_M (5 cm)
  ]
  ever = [True, True, False, False, False, False, False]
  final = [True, False, False, False, False, False, False]
  out = cf.classify(_trace(eps, ever, final), target=np.zeros(len(eps), int), rest_z_m=REST)
  assert out == ["success", "success, then dropped", "wrong object", "never reached", "closed, no lift",
                 "reached, never closed", "lifted too little"]
  assert set(out) <= set(cf.OUTCOMES)


def test_lifted_but_away_from_the_grasp_point_is_not_held():
  obj, grasp, hand = _episode(grasp_to=0, lift=0.1, close_at=8)
  grasp[10:] = obj[10:, 0] + np.array([0.0, 0.0, 0.2])  # knocked up, the gripper 20 cm away
  out = cf.classify(_trace([(obj, grasp, hand)], [False], [False]), target=np.zeros(1, int), rest_z_m=REST)
  assert out == ["lifted, not held"]


def test_the_target_is_per_episode():
  ep = _episode(grasp_to=1, lift=0.1, lift_obj=1, close_at=8)
  out = cf.classify(_trace([ep, ep], [False, False], [False, False]), target=np.array([0, 1]), rest_z_m=REST)
  assert out == ["wrong object", "lifted, not held"]


def _carry(T=30, release_at=None, release_xy=(0.0, 0.0), drop_at=None):
  """Cube 0 is lifted 10 cm at step 10 and carried towards object 1 (the goal, at x = 0.2); the hand
  opens at ``release_at`` with the cube at ``release_xy``, or the cube falls out at ``drop_at``."""
  obj, grasp, hand = _episode(T=T, grasp_to=0, lift=0.1, close_at=8)
  for t in range(10, T + 1):
    obj[t, 0, 0] = min(0.2, 0.02 * (t - 10))
    grasp[t] = obj[t, 0]
  if release_at is not None:
    obj[release_at:, 0, :2] = release_xy
    grasp[release_at:] = obj[release_at:, 0]
    hand[release_at:] = 0.04
  if drop_at is not None:
    obj[drop_at:, 0] = (obj[drop_at, 0, 0], 0.0, 0.02)  # fell back onto the table, hand still closed
  return obj, grasp, hand


def test_a_carry_task_says_where_the_lifted_object_went():
  eps = [_carry(drop_at=14),                                 # fell out at x = 0.08, 12 cm from the goal
         _carry(release_at=15, release_xy=(0.1, 0.0)),       # opened 10 cm short of the goal
         _carry(release_at=25, release_xy=(0.2, 0.01)),      # opened over the goal: not resting on it
         _carry()]                                           # carried to the goal, never opened
  n = len(eps)
  out = cf.classify(_trace(eps, [False] * n, [False] * n), target=np.zeros(n, int), rest_z_m=REST,
                    goal=np.ones(n, int))
  assert out == ["carried, dropped on the way", "carried, released off goal", "carried, released on goal",
                 "carried, never released"]
  assert set(out) <= set(cf.OUTCOMES)
  # Without a goal the same episodes keep the pick outcome.
  assert cf.classify(_trace(eps[:1], [False], [False]), target=np.zeros(1, int), rest_z_m=REST) == ["lifted, not held"]
