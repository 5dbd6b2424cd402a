"""experiments/expert_sweep.py: variant lines are checked before anything runs (no rollouts here)."""

import pathlib
import sys

import numpy as np
import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "experiments"))
import expert_sweep  # noqa: E402

_MOD = "ucag_jax.data.plans_bimanual"


def test_overrides_take_the_constants_own_dtype_and_shape():
  out = expert_sweep.coerce_overrides(_MOD, {"_HU_GIVE_CARRY_DZ_M": [0.02, 0.06], "_HU_RETRY_PHASE": 27.0})
  assert out["_HU_GIVE_CARRY_DZ_M"].dtype == np.float32 and out["_HU_GIVE_CARRY_DZ_M"].shape == (2,)
  assert type(out["_HU_RETRY_PHASE"]) is int
  with pytest.raises(KeyError, match="no constant"):
    expert_sweep.coerce_overrides(_MOD, {"_HU_NO_SUCH": 1.0})
  with pytest.raises(ValueError, match="shape"):
    expert_sweep.coerce_overrides(_MOD, {"_HU_GIVE_CARRY_DZ_M": [0.02]})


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
    expert_sweep.check_variant(_MOD, variant)


def test_a_variant_may_name_its_seeds():
  expert_sweep.check_variant(_MOD, {"name": "hi", "seeds": [46, 73, 77], "set": {"_HU_GIVE_YAW_SHORT_RAD": [0.1, 0.0]}})
