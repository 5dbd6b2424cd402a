"""``experiments/bench_eval.py --breakdown``'s arithmetic: the component split adds up, the ceilings are
consistent with it, the C baseline's totals use the common wall span (no JAX compiles here)."""

import pathlib
import sys
import types

import numpy as np
import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "experiments"))
import _eval_breakdown as bd  # noqa: E402

T = {"reset": 0.8, "render": 0.05, "policy": 0.02, "physics": 0.30, "e2e": 15.0}


def test_split_adds_up_to_the_end_to_end_time():
  B, k, n_plan, views = 4096, 5, 40, 2
  s = bd.split(B, k, n_plan, views, T)
  rows = {r["component"]: r for r in s["rows"]}
  assert [r["calls"] for r in s["rows"]] == [1, n_plan, n_plan, n_plan]
  assert s["parts_s"] == pytest.approx(0.8 + n_plan * (0.05 + 0.02 + 0.30))
  assert s["parts_s"] + s["other_s"] == pytest.approx(T["e2e"])
  assert sum(r["share"] for r in s["rows"]) + s["other_s"] / T["e2e"] == pytest.approx(1.0)
  steps = B * n_plan * k
  assert s["env_steps"] == steps
  for r in s["rows"]:  # the ceiling a component sets: env steps over its own seconds; share = e2e rate / ceiling
    assert r["alone_env_steps_per_s"] * r["episode_s"] == pytest.approx(steps)
    assert r["share"] == pytest.approx((steps / T["e2e"]) / r["alone_env_steps_per_s"])
  # parts run one after another: their combined rate is the harmonic sum of the ceilings, below each
  assert 1 / s["parts_env_steps_per_s"] == pytest.approx(sum(1 / r["alone_env_steps_per_s"] for r in s["rows"]))
  assert s["parts_env_steps_per_s"] < min(r["alone_env_steps_per_s"] for r in s["rows"])
  assert rows["render"]["throughput"] == pytest.approx(B * views / 0.05)  # images/s
  assert rows["physics"]["throughput"] == pytest.approx(B * k / 0.30)  # control steps/s


def test_split_without_end_to_end_has_no_shares():
  s = bd.split(16, 5, 2, 2, {n: v for n, v in T.items() if n != "e2e"})
  assert s["e2e_s"] is None and s["other_s"] is None and all(r["share"] is None for r in s["rows"])


def test_c_summary_divides_by_the_common_wall_span():
  done = [dict(env_steps=1600, episodes=8, successes=1, t_start=100.0, t_end=160.0),
          dict(env_steps=3200, episodes=16, successes=0, t_start=100.5, t_end=164.0)]
  c = bd.c_summary(done)
  assert c["wall_s"] == pytest.approx(64.0)
  assert c["env_steps_per_s"] == pytest.approx(4800 / 64.0)
  assert c["episodes_per_hour"] == pytest.approx(3600 * 24 / 64.0)
  assert (c["procs"], c["successes"]) == (2, 1)


def test_episode_steps_round_up_to_whole_chunks_and_say_when_shortened():
  env = types.SimpleNamespace(task=types.SimpleNamespace(family="single_arm"))
  full = bd.families.get("single_arm").max_steps
  assert bd.episode_steps(env, 5) == (int(np.ceil(full / 5)) * 5, int(np.ceil(full / 5)), True)
  assert bd.episode_steps(env, 5, 12) == (15, 3, False)
