"""Humanoid (gr1) expert plans: every humanoid task has one, and it solves a fixed seed in C MuJoCo
(real contacts: a friction grasp, nothing teleported), with the task's own success check."""

import dataclasses

import numpy as np
import pytest

from ucag_jax import experts
from ucag_jax.experts.plans import handover
from ucag_jax.sim import envs
from ucag_jax.sim import tasks

# A seed each plan solves (success rates over 200 seeds: experiments/results/expert_success_humanoid_cpu.md).
_SEEDS = {"lift_object": 0, "object_in_box": 0, "tray_to_plate": 1, "handover_object": 2}


def test_every_humanoid_task_has_a_plan():
  assert sorted(t.name for t in tasks.tasks_for("gr1")) == sorted(_SEEDS)
  for name in _SEEDS:
    experts.get(name, "gr1")  # raises KeyError when missing


# handover_object is also solved by the handover tests below; it and two of the three one-plan tasks
# (every gr1 plan is also in the 200-seed expert tables) run their fixed seed in `make test-slow`
_FAST_PLAN = "object_in_box"
@pytest.mark.parametrize("name", [n if n == _FAST_PLAN else pytest.param(n, marks=pytest.mark.slow)
                                  for n in sorted(_SEEDS)])
def test_gr1_plan_solves_a_fixed_seed(name):
  env = envs.Env("gr1", tasks.get_task(name), backend="c", image_size=8)
  seeds = np.array([_SEEDS[name]])
  res = experts.run(env, experts.seed_keys(seeds), record=False, seeds=seeds)
  assert res.success.all(), (name, res.success_step)
  # It ended by the settle rule within the plan, not by running out of steps.
  state = env.reset_batch(experts.seed_keys(seeds))
  scripts = experts.Expert(env).scripts(state, env.observe(state))
  assert int(res.n_steps[0]) < int(np.asarray(scripts.phase_end)[0, -1])


def test_handover_receiver_is_replanned_on_where_the_object_lies():
  """The receiver's phases (from its re-plan phase on, the second attempt's included) follow the
  object's pose at the re-plan; the giver's phases and everything before stay as first planned."""
  env = envs.Env("gr1", tasks.get_task("handover_object"), backend="c", image_size=8)
  expert = experts.Expert(env)
  assert expert.replan_phases == experts.get("handover_object", "gr1").replan_phases
  assert expert.replan_phases == ("redrag_above", "receive_above", "retry_above")
  seeds = np.array([_SEEDS["handover_object"]])
  state = env.reset_batch(experts.seed_keys(seeds))
  obs = env.observe(state)
  first = expert.scripts(state, obs)
  k = first.phase_index("receive_above")
  assert expert.replan_steps(first)[1] == int(np.asarray(first.phase_end)[0, k - 1])
  p1, R = expert.controller.anchors(state, obs)[1], np.asarray(obs.R_world)
  giver = int(np.asarray(state.task.choice)[0, 1])
  recv = 1 - giver
  name = ("bread", "carton")[int(np.asarray(state.task.choice)[0, 0])]
  adr = env.scene.static.object_qpos_adr[env.scene.static.object_index(name)]

  def replanned_with_object_at(xy):
    q = np.array(state.qpos)
    q[0, adr:adr + 2] = xy
    return expert.replan(first, dataclasses.replace(state, qpos=q), p1, R, phase="receive_above")

  a = replanned_with_object_at((0.10, 0.01))
  b = replanned_with_object_at((0.12, -0.02))
  ta, tb, t0 = (np.asarray(s.target_world)[0] for s in (a, b, first))
  np.testing.assert_array_equal(ta[:k], t0[:k])  # what has happened is kept
  np.testing.assert_array_equal(ta[k:, giver], tb[k:, giver])
  np.testing.assert_allclose(tb[k:, recv, :2] - ta[k:, recv, :2], np.broadcast_to([0.02, -0.03], (len(ta) - k, 2)),
                             atol=1e-6)
  # The object still on the giver's side (the start state): the plan is unchanged.
  same = expert.replan(first, state, p1, R, phase="receive_above")
  np.testing.assert_allclose(np.asarray(same.target_world)[0], t0, atol=1e-6)


@pytest.mark.slow  # `make test-slow`; the re-plan on where the object lies is tested fast (test_handover_receiver_is_replanned_on_where_the_object_lies)
def test_handover_receiver_takes_the_object_again_when_its_first_grasp_fails():
  """Seed 48: the receiver's first grasp of the loaf does not hold it; the episode does not end
  there but runs the second attempt (re-planned on where the loaf lies), which holds it. An
  episode whose first attempt succeeds ends in the first attempt's hold phase (``end_phase``)."""
  env = envs.Env("gr1", tasks.get_task("handover_object"), backend="c", image_size=8)
  expert = experts.Expert(env)
  seeds = np.array([48, _SEEDS["handover_object"]])
  res = experts.run(env, experts.seed_keys(seeds), record=False, seeds=seeds, expert=expert)
  state = env.reset_batch(experts.seed_keys(seeds))
  scripts = expert.scripts(state, env.observe(state))
  ends = np.asarray(scripts.phase_end)[0]
  retry = scripts.phase_index("retry_above")
  assert expert.end_phase == experts.get("handover_object", "gr1").end_phase == "receive_hold"
  end = scripts.phase_index(expert.end_phase)
  assert end < retry
  np.testing.assert_array_equal(expert.end_start(scripts), ends[end - 1])
  assert res.success.all(), res.success_step
  assert res.n_steps[0] > ends[scripts.phase_index("retry_approach")]  # held only once the second attempt closed
  assert ends[end - 1] <= res.n_steps[1] < ends[retry - 1]  # the first attempt held, and ended it


@pytest.mark.slow  # `make test-slow`: kept out of `make test`'s 15-minute budget
def test_handover_loaf_is_turned_back_along_x_and_taken_by_the_receiver():
  """The loaf, carried over low, turns ~50 deg in the giver's hand; released above the table,
  pressed and dragged by the withdrawing open hand it lies along x again (within 20 deg), upright
  and on the receiver's side of the midline when the receiver's phases begin, and the receiver
  then holds it."""
  from ucag_jax import geometry
  import jax.numpy as jnp
  env = envs.Env("gr1", tasks.get_task("handover_object"), backend="c", image_size=8)
  expert = experts.Expert(env)
  seeds = np.array([5])
  res = experts.run(env, experts.seed_keys(seeds), record=True, seeds=seeds, expert=expert)
  choice = np.asarray(res.params.choice)[0]
  assert choice[0] == 0  # the loaf
  state = env.reset_batch(experts.seed_keys(seeds))
  scripts = expert.scripts(state, env.observe(state))
  t = expert.replan_steps(scripts)[1]  # the receiver's re-plan
  st = env.scene.static
  # Carried over low (HandoverTuning.give_carry_dz_m): the loaf's centre stays within 2.5 cm of
  # its resting height while the giver carries it to the spot (its phase "carry").
  ends = np.asarray(scripts.phase_end)[0]
  carry = scripts.phase_index("carry")
  qpos_carry = res.frames["qpos"][0, ends[carry - 1]:ends[carry]]
  carry_z = np.asarray([st.object_poses(q)[st.object_index("bread"), 2] for q in qpos_carry])
  rest_z = float(np.asarray(st.object_poses(res.frames["qpos"][0, 0]))[st.object_index("bread"), 2])
  assert carry_z.max() - rest_z < 0.025, carry_z.max() - rest_z
  pose = np.asarray(st.object_poses(res.frames["qpos"][0, t]))[st.object_index("bread")]
  R = np.asarray(geometry.quat_to_matrix(jnp.asarray(pose[3:7])))
  yaw = np.degrees(np.arctan2(R[1, 0], R[0, 0]))
  assert min(abs(yaw), 180 - abs(yaw)) < 20, yaw
  assert R[2, 2] > np.cos(np.radians(10))  # upright
  towards_receiver = 1.0 if choice[1] == 1 else -1.0  # the right hand gives: the receiver is at +y
  assert towards_receiver * pose[1] > 0.0, pose[:3]
  assert res.success.all()


def test_handover_phases_are_looked_up_by_name(monkeypatch):
  """A phase row added at the front of the handover shifts every phase by one, and the re-plan,
  end, carry-tilt and giver-yaw phases with them: each named phase plans the same targets,
  orientations and openness as before, the re-plan and end steps move by the row's length."""
  env = envs.Env("gr1", tasks.get_task("handover_object"), backend="c", image_size=8)
  seeds = np.array([_SEEDS["handover_object"], 5])  # a carton and a loaf
  state = env.reset_batch(experts.seed_keys(seeds))
  obs = env.observe(state)
  expert = experts.Expert(env)
  before = expert.scripts(state, obs)
  rows = handover._rows
  pause_steps = 7
  monkeypatch.setattr(handover, "_rows", lambda t, g: [handover.Row("pause", pause_steps, g.home_g, 1.0, g.home_r,
                                                                     1.0, 0.02, g.tilt)] + rows(t, g))
  longer = experts.Expert(env)
  after = longer.scripts(state, obs)
  assert after.phase_names == ("pause",) + before.phase_names
  for name in expert.replan_phases + (expert.end_phase,) + handover.GIVE_CARRY_PHASES + handover.GIVE_YAW_PHASES:
    assert after.phase_index(name) == before.phase_index(name) + 1
  assert longer.replan_steps(after) == tuple(s + pause_steps for s in expert.replan_steps(before))
  np.testing.assert_array_equal(longer.end_start(after), expert.end_start(before) + pause_steps)
  for field in ("target_world", "gamma", "max_step_m", "approach_world", "closing_world"):
    np.testing.assert_allclose(np.asarray(getattr(after, field))[:, 1:], np.asarray(getattr(before, field)),
                               atol=1e-6, err_msg=field)
