"""Humanoid (gr1) expert plans: every humanoid task has one, and it solves a fixed seed in C MuJoCo
(real contacts: a friction grasp, nothing teleported), with the task's own success check."""

import numpy as np
import pytest

from ucag_jax.data import experts
from ucag_jax.sim import envs
from ucag_jax.sim import tasks

# A seed each plan solves (success rates over 200 seeds: experiments/results/expert_success_humanoid_cpu.md).
_SEEDS = {"lift_object": 0, "object_in_box": 0, "tray_to_plate": 1, "handover_object": 2}


def test_every_humanoid_task_has_a_plan():
  assert sorted(t.name for t in tasks.tasks_for("gr1")) == sorted(_SEEDS)
  for name in _SEEDS:
    experts.get_plan(name, "gr1")  # raises KeyError when missing


@pytest.mark.parametrize("name", sorted(_SEEDS))
def test_gr1_plan_solves_a_fixed_seed(name):
  env = envs.Env("gr1", tasks.get_task(name), backend="c", image_size=8)
  seeds = np.array([_SEEDS[name]])
  res = experts.run(env, experts.seed_keys(seeds), record=False, seeds=seeds)
  assert res.success.all(), (name, res.success_step)
  # It ended by the settle rule within the plan, not by running out of steps.
  state = env.reset_batch(experts.seed_keys(seeds))
  scripts = experts.Expert(env).scripts(state, env.observe(state))
  assert int(res.n_steps[0]) < int(np.asarray(scripts.phase_end)[0, -1])
