"""The layouts equal the paper's Appendix A.3 tables, slot by slot."""

import numpy as np
import pytest

from ucag_jax import layout

# Paper Table A.1 (motion, inclusive ranges) and Table A.2 (command).
PAPER_MOTION = {"left": (0, 9), "right": (10, 19), "camera": (20, 29)}
PAPER_COMMAND = {
    "left_arm": (0, 9), "left_ee": (10, 19), "left_hand": (20, 29), "right_arm": (30, 39),
    "right_ee": (40, 49), "right_hand": (50, 59), "waist": (60, 69), "base": (70, 79),
}
# Paper Table A.3: LIBERO / RoboTwin / RoboCasa GR-1 columns.
PAPER_ACTIVATION = {
    "single_arm": [(0, 9), (20, 29)],
    "bimanual": [(0, 9), (20, 39), (50, 59)],
    "humanoid": [(0, 9), (20, 39), (50, 69)],
    "human_hand": [],
}


def test_dims():
  assert layout.MOTION_DIM == 30 and layout.COMMAND_DIM == 80 and layout.HORIZON == 30


@pytest.mark.parametrize("name", PAPER_MOTION)
def test_motion_blocks(name):
  s = layout.MOTION_BLOCKS[name]
  assert (s.start, s.stop - 1) == PAPER_MOTION[name]


@pytest.mark.parametrize("name", PAPER_COMMAND)
def test_command_blocks(name):
  s = layout.CMD_BLOCKS[name]
  assert (s.start, s.stop - 1) == PAPER_COMMAND[name]


def test_blocks_tile_without_overlap():
  for blocks, n in ((layout.MOTION_BLOCKS, 30), (layout.CMD_BLOCKS, 80)):
    covered = np.concatenate([np.arange(80)[s] for s in blocks.values()])
    assert sorted(covered.tolist()) == list(range(n))


def test_arm_fields_order():
  # Δp0 xyz, Δp1 xyz, sin Δψ, cos Δψ, γ, pad (Eq. in A.3).
  f = layout.ARM_FIELDS
  assert [(f[k].start, f[k].stop) for k in ("dp0", "dp1", "sin_dpsi", "cos_dpsi", "gripper", "pad")] == \
      [(0, 3), (3, 6), (6, 7), (7, 8), (8, 9), (9, 10)]
  c = layout.CAMERA_FIELDS
  assert [(c[k].start, c[k].stop) for k in ("dt", "r6", "pad")] == [(0, 3), (3, 9), (9, 10)]
  e = layout.EE_FIELDS
  assert [(e[k].start, e[k].stop) for k in ("xyz", "r6", "pad")] == [(0, 3), (3, 9), (9, 10)]


@pytest.mark.parametrize("family", PAPER_ACTIVATION)
def test_activation_table(family):
  assert layout.active_command_ranges(family) == PAPER_ACTIVATION[family]
  m = layout.family_command_mask(family)
  expect = np.zeros(80, bool)
  for lo, hi in PAPER_ACTIVATION[family]:
    expect[lo:hi + 1] = True
  np.testing.assert_array_equal(m, expect)


# Per-embodiment valid slots: leading slots of active blocks, in joint order.
EXPECTED_COMMAND_SLOTS = {
    "panda": list(range(0, 7)) + [20],
    "aloha": list(range(0, 6)) + [20] + list(range(30, 36)) + [50],
    "arx": list(range(0, 6)) + [20] + list(range(30, 36)) + [50],
    "gr1": list(range(0, 7)) + list(range(20, 26)) + list(range(30, 37)) + list(range(50, 56))
           + [60, 61, 62],
    "human_hand": [],
}


@pytest.mark.parametrize("name", EXPECTED_COMMAND_SLOTS)
def test_command_mask_per_embodiment(name):
  m = layout.command_mask(name)
  assert m.shape == (80,) and m.dtype == bool
  assert np.flatnonzero(m).tolist() == EXPECTED_COMMAND_SLOTS[name]


@pytest.mark.parametrize("name,camera_moves,expected", [
    ("panda", False, list(range(0, 9))),
    ("aloha", False, list(range(0, 9)) + list(range(10, 19))),
    ("gr1", True, list(range(0, 9)) + list(range(10, 19)) + list(range(20, 29))),
    ("human_hand", True, list(range(0, 9)) + list(range(20, 29))),
    ("human_hand", False, list(range(0, 9))),
])
def test_motion_mask(name, camera_moves, expected):
  m = layout.motion_mask(name, camera_moves=camera_moves)
  assert m.shape == (30,) and m.dtype == bool
  assert np.flatnonzero(m).tolist() == expected
  # Pads are always masked.
  assert not m[9] and not m[19] and not m[29]


def test_unknown_family_message():
  with pytest.raises(ValueError, match="expected one of"):
    layout.family_command_mask("tripod")


def test_pack_unpack_motion_roundtrip():
  rng = np.random.default_rng(0)
  dp0, dp1 = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
  s, c, gr = rng.normal(size=5), rng.normal(size=5), rng.uniform(size=5)
  left = layout.pack_arm(dp0, dp1, s, c, gr)
  right = layout.pack_arm(dp1, dp0, c, s, gr)
  cam = layout.pack_camera(dp0, rng.normal(size=(5, 6)))
  g = layout.pack_motion(left, right, cam)
  assert g.shape == (5, 30)
  assert np.all(g[:, [9, 19, 29]] == 0)
  u = layout.unpack_motion(g)
  np.testing.assert_array_equal(u["left"]["dp0"], dp0)
  np.testing.assert_array_equal(u["right"]["dp0"], dp1)
  np.testing.assert_array_equal(u["left"]["sin_dpsi"], s)
  np.testing.assert_array_equal(u["left"]["gripper"], gr)
  np.testing.assert_array_equal(u["camera"]["dt"], dp0)


def test_pack_unpack_command_roundtrip():
  rng = np.random.default_rng(1)
  arm, hand, waist = rng.normal(size=(4, 7)), rng.normal(size=(4, 1)), rng.normal(size=(4, 3))
  u, mask = layout.pack_command({"left_arm": arm, "left_hand": hand, "waist": waist})
  assert u.shape == (4, 80) and mask.shape == (4, 80)
  assert np.flatnonzero(mask[0]).tolist() == list(range(7)) + [20, 60, 61, 62]
  assert np.all(u[~mask] == 0)
  back = layout.unpack_command(u, {"left_arm": 7, "left_hand": 1, "waist": 3})
  np.testing.assert_array_equal(back["left_arm"], arm)
  np.testing.assert_array_equal(back["waist"], waist)


def test_pack_command_errors():
  with pytest.raises(ValueError, match="unknown command blocks"):
    layout.pack_command({"tail": np.zeros((1, 2))})
  with pytest.raises(ValueError, match="at most 10"):
    layout.pack_command({"left_arm": np.zeros((1, 11))})
  with pytest.raises(ValueError, match="last dimension 30"):
    layout.unpack_motion(np.zeros((3, 29)))


def test_pack_works_under_jit():
  import jax
  import jax.numpy as jnp
  f = jax.jit(lambda a: layout.pack_command({"left_arm": a})[0])
  out = f(jnp.ones((2, 7)))
  assert out.shape == (2, 80) and float(out[:, :7].sum()) == 14.0
