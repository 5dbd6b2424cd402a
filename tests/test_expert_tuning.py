"""Tuned constants of the expert plans: typed variants for sweeps (``tuning.override`` /
``check_variant``), the committed sweep files still check, and a variant reaches the plan."""

import dataclasses
import json
import pathlib

import numpy as np
import pytest

from ucag_jax import experts
from ucag_jax.experts import tuning
from ucag_jax.experts.plans import handover
from ucag_jax.sim import envs
from ucag_jax.sim import tasks

_SWEEPS = pathlib.Path(__file__).resolve().parents[1] / "experiments" / "sweeps"


def test_overrides_take_the_fields_own_type_and_shape():
  t = tuning.override(handover.TUNING, {"give_carry_dz_m": [0.02, 0.06], "push_steps": 25.0,
                                        "humanoid.tilt_rad": 0.2})
  assert t.give_carry_dz_m == (0.02, 0.06) and type(t.push_steps) is int and t.push_steps == 25
  assert t.humanoid.tilt_rad == 0.2 and handover.TUNING.humanoid.tilt_rad == 0.3  # the default stays
  assert tuning.f32(t.give_carry_dz_m).dtype == np.float32
  assert t == dataclasses.replace(handover.TUNING, give_carry_dz_m=(0.02, 0.06), push_steps=25,
                                  humanoid=dataclasses.replace(handover.TUNING.humanoid, tilt_rad=0.2))
  with pytest.raises(KeyError, match="no constant"):
    tuning.override(handover.TUNING, {"no_such": 1.0})
  with pytest.raises(ValueError, match="shape"):
    tuning.override(handover.TUNING, {"give_carry_dz_m": [0.02]})
  with pytest.raises(ValueError, match="integer"):
    tuning.override(handover.TUNING, {"push_steps": 2.5})


def test_float32_defaults_round_trip_exactly():
  """A default computed in float32 (np.radians of a float32 array) is stored so that the plan gets
  exactly the float32 values it was tuned with."""
  want = np.radians(np.array([28.0, 62.0], np.float32))
  np.testing.assert_array_equal(tuning.f32(handover.TUNING.redrag_yaw_rad), want)


@pytest.mark.parametrize("variant, match", [
    ({"set": {}}, "name"),
    ({"name": "a", "sets": {}}, "unknown keys"),
    ({"name": "a", "seeds": []}, "non-empty list"),
    ({"name": "a", "seeds": [1, 2.5]}, "non-empty list"),
    ({"name": "a", "seeds": [3, 3]}, "repeat"),
    ({"name": "a", "seeds": [3], "seed_offset": 1000}, "not both"),
])
def test_a_variant_that_cannot_run_is_refused(variant, match):
  with pytest.raises(ValueError, match=match):
    tuning.check_variant(handover.TUNING, variant)


def test_a_variant_may_name_its_seeds():
  t = tuning.check_variant(handover.TUNING, {"name": "hi", "seeds": [46, 73, 77], "set": {"give_yaw_short_rad": [0.1, 0.0]}})
  assert t.give_yaw_short_rad == (0.1, 0.0)


@pytest.mark.parametrize("path", sorted(_SWEEPS.glob("*.jsonl")), ids=lambda p: p.name)
def test_the_committed_sweep_files_check_against_the_handover_tuning(path):
  base = experts.get("handover_object", "gr1").tuning
  for line in path.read_text().splitlines():
    if line.strip():
      tuning.check_variant(base, json.loads(line))


def test_a_tuning_variant_reaches_the_plan():
  """``Expert(env, tuning=...)``: panda pick_cube lifted 5 cm higher plans its "lift" and "hold" phases
  5 cm higher and nothing else; a tuning of another plan's type is refused."""
  env = envs.Env("panda", tasks.get_task("pick_cube"), backend="c", image_size=8)
  state = env.reset_batch(experts.seed_keys([0]))
  obs = env.observe(state)
  base = experts.Expert(env)
  high = experts.Expert(env, tuning=dataclasses.replace(base.tuning, lift_m=base.tuning.lift_m + 0.05))
  a, b = (np.asarray(e.scripts(state, obs).target_world)[0] for e in (base, high))
  k = [base.scripts(state, obs).phase_index(name) for name in ("lift", "hold")]
  np.testing.assert_allclose(b[k, 0] - a[k, 0], [[0.0, 0.0, 0.05]] * 2, atol=1e-6)
  np.testing.assert_array_equal(np.delete(b, k, axis=0), np.delete(a, k, axis=0))
  with pytest.raises(TypeError, match="must be a PandaTuning"):
    experts.Expert(env, tuning=handover.TUNING)
