"""Why closed-loop episodes fail: each episode of a policy sorted into one outcome, on the C backend.

  python experiments/closedloop_failures.py [CKPT] [--embodiment panda] [--task pick_cube]
      [--episodes 50] [--k 5] [--mode analytic] [--policy learned|oracle] [--json OUT]

The episodes are those of the evaluation suite (the task's in-distribution
seeds, ``suites.SUITES``) and run through the harness's own pieces
(``rollout.start``, ``rollout.observe_fn``, the policy's ``act``,
``Env.step``), so the success counts equal ``python -m ucag_jax.eval`` on the
same seeds. After every control step it records, per episode, every scene
object's position, manipulator 0's grasp point (p1, world frame, m) and the
first hand slot's proprioception, and sorts the episode into the first
outcome that holds:

  success                 the task check held, and still holds at the last step
  success, then dropped   it held at some step, but not at the last one
  wrong object            another object rose >= 2 cm, or the grasp point came within
                          3 cm of another object before it came within 3 cm of the target
  never reached           the grasp point never came within 3 cm of the target object
  closed, no lift         reached, the hand closed, the target never rose 2 cm
  reached, never closed   reached, the hand never closed, the target never rose 2 cm
  lifted too little       the target rose 2 cm but never ``predicates.LIFT_M`` above its rest
  lifted, not held        lifted enough, but never while within ``HOLD_DIST_M`` of the grasp point

A task that carries the named object to a second one (place_cube_on_plate,
stack_cubes: the instruction names two) has its lifted failures split by where
the object went after its first lift, against the second object's position
(the goal, compared in the table plane, :data:`GOAL_XY_M`):

  carried, dropped on the way   it left the grasp point while the hand was still closed,
                                away from the goal
  carried, released off goal    the hand opened with the object away from the goal
  carried, released on goal     the hand opened over the goal, the check never held
  carried, never released       the hand is still closed at the last step

"Closed" is the hand slot below half its value at the episode's start (the
panda's finger opening, m). The outcomes after "never reached" describe tasks
that lift the named object (pick, place, stack); a push never lifts, so its
failures read "closed, no lift" or "reached, never closed". The table gives
counts and, per outcome, the first few seeds (for ``python -m ucag_jax.eval
--videos``).
"""

from __future__ import annotations

import argparse
import collections
import json

import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax import experts
from ucag_jax import layout
from ucag_jax.eval import policies, rollout, suites
from ucag_jax.sim import envs, tasks
from ucag_jax.sim.tasks import predicates

REACH_M = 0.03
RISE_M = 0.02
GOAL_XY_M = 0.04
CARRY_TASKS = ("place_cube_on_plate", "stack_cubes")
CARRY_OUTCOMES = ("carried, dropped on the way", "carried, released off goal", "carried, released on goal",
                  "carried, never released")
OUTCOMES = ("success", "success, then dropped", "wrong object", "never reached", "closed, no lift",
            "reached, never closed", "lifted too little", "lifted, not held") + CARRY_OUTCOMES


def run(env, pol, seeds, max_steps: int):
  """Closed loop of ``pol`` from ``seeds``; returns per-step arrays and the success flags.

  Returns:
    dict with ``obj (T+1, B, O, 3)``, ``grasp (T+1, B, 3)`` (manipulator 0),
    ``hand (T+1, B)``, ``ever (B,)``, ``final (B,)``, ``choice (B, C)``.
  """
  state, setup, _ = rollout.start(env, seeds)
  observe = rollout.observe_fn(env, None)
  obs_of = lambda st: observe(setup, *(jnp.asarray(x) for x in ((st.qpos,) + tuple(env.poses(st)))))
  hand_slots = layout.command_block_mask(("left_hand", "right_hand"))
  hand = int(np.flatnonzero(np.asarray(env.robot.command_mask) & hand_slots)[0])
  geom = jax.jit(jax.vmap(lambda q: (env.static.object_poses(q)[:, :3], env.static.grasp_points(q)[0])))
  obs = obs_of(state)
  ctx = pol.init(env, state, obs, setup)
  act = rollout.act_fn(pol)
  objs, grasps, hands = [], [], []

  def record(st, ob):
    o, g = geom(jnp.asarray(st.qpos))
    objs.append(np.asarray(o)), grasps.append(np.asarray(g)), hands.append(np.asarray(ob.proprio)[:, hand])

  record(state, obs)
  k = int(pol.k)
  for i in range(-(-max_steps // k)):
    obs = obs_of(state) if i else obs
    chunk, mask = act(ctx, obs, jnp.asarray(i * k, jnp.int32), experts.targets_80(env, jnp.asarray(state.ctrl)))
    chunk, mask = np.asarray(chunk, np.float64), np.asarray(mask)
    for j in range(k):
      state = env.step(state, chunk[:, j], mask)
      record(state, obs_of(state))
  return dict(obj=np.stack(objs), grasp=np.stack(grasps), hand=np.stack(hands),
              ever=np.asarray(state.ever_success, bool), final=np.asarray(state.success, bool),
              choice=np.asarray(state.task.choice))


def classify(trace: dict, target, rest_z_m, goal=None) -> list[str]:
  """One outcome (:data:`OUTCOMES`) per episode of a :func:`run` trace (numpy only).

  Args:
    trace: :func:`run`'s ``obj (T+1, B, O, 3)``, ``grasp (T+1, B, 3)``, ``hand (T+1, B)``,
      ``ever (B,)`` and ``final (B,)``.
    target: ``(B,)`` index of the object the instruction names first, per episode.
    rest_z_m: ``(O,)`` each object's centre height resting on the table (m).
    goal: ``(B,)`` index of the object the target is carried to (the second named), or ``None``
      for tasks that carry nothing; with it, lifted failures become :data:`CARRY_OUTCOMES`.
  """
  rise = trace["obj"][..., 2] - trace["obj"][:1, ..., 2]                      # (T+1, B, O)
  dist = np.linalg.norm(trace["obj"] - trace["grasp"][:, :, None], axis=-1)   # (T+1, B, O)
  closed = trace["hand"] < 0.5 * trace["hand"][:1]
  lift_m = trace["obj"][..., 2] - np.asarray(rest_z_m)
  n_obj = trace["obj"].shape[2]
  out = []
  for b, tgt in enumerate(np.asarray(target)):
    if trace["ever"][b]:
      out.append("success" if trace["final"][b] else "success, then dropped")
      continue
    others = [o for o in range(n_obj) if o != tgt]
    reach_t = np.flatnonzero(dist[:, b, tgt] <= REACH_M)
    first_reach = reach_t[0] if len(reach_t) else np.inf
    other_first = min((np.flatnonzero(dist[:, b, o] <= REACH_M)[0] for o in others
                       if np.any(dist[:, b, o] <= REACH_M)), default=np.inf)
    lifted = lift_m[:, b, tgt] >= predicates.LIFT_M
    if any(rise[:, b, o].max() >= RISE_M for o in others) or other_first < first_reach:
      out.append("wrong object")
    elif not len(reach_t):
      out.append("never reached")
    elif rise[:, b, tgt].max() < RISE_M:
      out.append("closed, no lift" if closed[first_reach:, b].any() else "reached, never closed")
    elif not lifted.any():
      out.append("lifted too little")
    elif goal is None:  # lifted, the check never held: never near enough the grasp point while lifted
      out.append("lifted, not held")
    else:
      out.append(_carry_outcome(trace, b, tgt, int(goal[b]), lifted, closed[:, b]))
  return out


def _carry_outcome(trace: dict, b: int, tgt: int, goal: int, lifted, closed) -> str:
  """Where episode ``b``'s target went after its first lift (``lifted (T+1,)``, ``closed (T+1,)`` bool)."""
  t0 = int(np.flatnonzero(lifted)[0])
  off_goal = np.linalg.norm(trace["obj"][:, b, tgt, :2] - trace["obj"][:, b, goal, :2], axis=-1) > GOAL_XY_M
  near = np.linalg.norm(trace["obj"][:, b, tgt] - trace["grasp"][:, b], axis=-1) <= predicates.HOLD_DIST_M
  after = np.arange(len(closed)) >= t0
  opened = np.flatnonzero(after & ~closed)
  lost = np.flatnonzero(after & closed & ~near & off_goal)
  if len(lost) and (not len(opened) or lost[0] < opened[0]):
    return "carried, dropped on the way"
  if not len(opened):
    return "carried, never released"
  return "carried, released off goal" if off_goal[opened[0]] else "carried, released on goal"


def targets_and_rest(env, choice) -> tuple[np.ndarray, np.ndarray]:
  """``(B,)`` target object index per episode (``task.named_objects``) and ``(O,)`` resting heights (m)."""
  st = env.static
  names = list(st.object_names)
  target = np.array([names.index(env.task.named_objects(c)[0]) for c in np.asarray(choice)])
  return target, float(st.table_top_z) + np.asarray(st.obj_half)[:, 2]


def carry_goals(env, choice):
  """``(B,)`` index of the object the target is carried to, for tasks in :data:`CARRY_TASKS`; else ``None``."""
  if env.task.name not in CARRY_TASKS:
    return None
  names = list(env.static.object_names)
  return np.array([names.index(env.task.named_objects(c)[1]) for c in np.asarray(choice)])


def main():
  ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  ap.add_argument("ckpt", nargs="?", default="assets/checkpoints/reference.npz")
  ap.add_argument("--embodiment", default="panda")
  ap.add_argument("--task", default="pick_cube")
  ap.add_argument("--episodes", type=int, default=50)
  ap.add_argument("--k", type=int, default=rollout.DEFAULT_K, help="control steps per re-planning")
  ap.add_argument("--mode", default="analytic", choices=("analytic", "learned"), help="the translator")
  ap.add_argument("--policy", default="learned", choices=("learned", "oracle"))
  ap.add_argument("--max-steps", type=int, default=0, help="default: the task family's")
  ap.add_argument("--json", default="", help="write the per-episode outcomes here")
  a = ap.parse_args()
  task = tasks.get_task(a.task)
  item = next(i for s in suites.SUITES.values() for i in s.items
              if i.embodiment == a.embodiment and i.task == a.task and i.perturbation is None)
  seeds = np.asarray(item.seeds(a.episodes), np.int64)
  if a.policy == "learned":
    params, cfg, path = policies.load_checkpoint(a.ckpt)
    env = envs.Env(a.embodiment, task, backend="c", image_size=cfg.image_size)
    pol = policies.LearnedPolicy(params, cfg, a.mode, k=a.k)
  else:
    path = "scripted expert"
    env = envs.Env(a.embodiment, task, backend="c")
    pol = policies.OraclePolicy(env)
  max_steps = a.max_steps or rollout.MAX_STEPS[task.family]
  trace = run(env, pol, seeds, max_steps)
  out = classify(trace, *targets_and_rest(env, trace["choice"]), goal=carry_goals(env, trace["choice"]))
  counts = collections.Counter(out)
  print(f"{path}; {a.embodiment}/{a.task}, {len(seeds)} suite seeds, k={pol.k}, translator {a.mode}, "
        f"{max_steps} control steps, C backend\n")
  print("| outcome | episodes | seeds (first 8) |")
  print("|---|---:|---|")
  for o in OUTCOMES:
    if counts[o]:
      s = [int(seeds[b]) for b in range(len(seeds)) if out[b] == o][:8]
      print(f"| {o} | {counts[o]} | {' '.join(map(str, s))} |")
  print(f"\nsuccess (ever) {int(trace['ever'].sum())} / {len(seeds)}, at the last step {int(trace['final'].sum())}")
  if a.json:
    with open(a.json, "w") as f:
      json.dump({"checkpoint": str(path), "seeds": seeds.tolist(), "outcomes": out}, f)


if __name__ == "__main__":
  main()
