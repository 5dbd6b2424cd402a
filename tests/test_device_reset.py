"""The evaluation reset on the device (issue 19): the same starts as the host loop it replaced, per family.

Oracle: ``ucag_jax.eval._host_reset.start``, the pre-issue-19 ``rollout.start``
kept verbatim. Integers, booleans, keys, text bytes and strings must be equal;
floats equal within ``ATOL`` (the jitted float32 arithmetic may round an ulp
apart from the per-episode eager calls: see ``ATOL``). The backends are compared the same way.
"""

import dataclasses
import functools

import jax
import numpy as np
import pytest

from ucag_jax import experts
from ucag_jax.eval import _host_reset, reset, rollout
from ucag_jax.sim import envs, perturb, tasks

SIZE = 8
SEEDS = tuple(range(20, 28))  # one per family (and none)
#: float32 results of the same arithmetic jitted vs eager (metres, radians, unitless). Measured: the layout
#: (``Env.initial``) 1 ulp apart, <= 6e-8 m, in any jit against the eager ``vmap`` (0 of 2,000 seeds of 5
#: tasks further); ``cam_delta`` <= 9e-8 (a float32 product where the host loop took float64); light
#: directions <= 6e-8. Everything else bit for bit.
ATOL = 1e-6
FAMILIES = (None,) + perturb.FAMILIES


def _perturbation(family, severity=0.5):
  return None if family is None else perturb.Perturbation(family, severity, seed=1000)


def _perturb_seeds(seeds, base, families):
  """As ``EpisodeSpec.of`` draws them: ``base + seed`` under a perturbation, the seed itself without."""
  fams = [f[0] if isinstance(f, tuple) else f for f in families]
  return np.where([f is not None for f in fams], seeds + base, seeds)


def _leaves(state, setup):
  s = (state.physics, state.qpos, state.ctrl, state.task, state.cam_path, state.step, state.success,
       state.ever_success)
  return jax.tree_util.tree_leaves_with_path((s, setup))


def _assert_same(got, want, what):
  (s1, e1, t1), (s0, e0, t0) = got, want
  assert t1 == t0, what
  for (path, a), (_, b) in zip(_leaves(s1, e1), _leaves(s0, e0), strict=True):
    a, b = np.asarray(a), np.asarray(b)
    name = f"{what} {jax.tree_util.keystr(path)}"
    assert a.shape == b.shape and a.dtype == b.dtype, (name, a.shape, b.shape, a.dtype, b.dtype)
    if np.issubdtype(a.dtype, np.floating):
      np.testing.assert_allclose(a, b, rtol=0, atol=ATOL, err_msg=name)
    else:
      np.testing.assert_array_equal(a, b, err_msg=name)


@pytest.fixture(scope="module")
def panda():
  return envs.Env("panda", tasks.get_task("place_cube_on_plate"), backend="c", image_size=SIZE, nthread=1)


@functools.cache
def _old(env, family, severity=0.5, given=None):
  """The host loop's start of SEEDS (one batch size throughout: its eager ops compile once)."""
  return _host_reset.start(env, SEEDS, _perturbation(family, severity), None if given is None else list(given))


def _row(out, b):
  state, setup, texts = out
  pick = lambda x: x[b:b + 1]  # noqa: E731
  return jax.tree_util.tree_map(pick, state), jax.tree_util.tree_map(pick, setup), texts[b:b + 1]


def _mixed_spec(families, severity):
  """One episode per family (row b: SEEDS[b] under families[b]), as ``EpisodeSpec.of`` would draw each."""
  seeds = np.asarray(SEEDS[:len(families)], np.int64)
  fam = np.asarray([perturb.FAMILIES.index(f or "noise") for f in families], np.int32)
  on = np.asarray([f is not None for f in families])
  return reset.EpisodeSpec(seeds, np.where(on, seeds + 1000, seeds), fam, np.where(on, severity, 0.0))


@pytest.mark.parametrize("family", FAMILIES, ids=lambda f: f or "none")
def test_device_reset_equals_host_loop_panda(panda, family):
  p = _perturbation(family)
  _assert_same(rollout.start(panda, SEEDS, p), _old(panda, family), family)


@pytest.mark.parametrize("severity", [0.75, 1.0])
def test_language_levels_and_given_instructions(panda, severity):
  p = _perturbation("language", severity)
  _assert_same(rollout.start(panda, SEEDS, p), _old(panda, "language", severity), severity)
  given = tuple(f"pick up the cube number {i}" for i in range(len(SEEDS)))
  _assert_same(rollout.start(panda, SEEDS, p, list(given)), _old(panda, "language", severity, given), "given")
  _assert_same(rollout.start(panda, SEEDS, None, list(given)), _old(panda, None, 0.5, given), "given")


def test_one_batch_mixes_families_and_compiles_once(panda):
  """Family and severity are per-episode data: a mixed batch gives each row its own family's start."""
  spec = _mixed_spec(FAMILIES, 0.5)
  mixed = reset.reset(panda, spec)
  dr = reset.for_env(panda)
  n_compiled = dr.fn._cache_size()
  for b, f in enumerate(FAMILIES):
    _assert_same(_row(mixed, b), _row(_old(panda, f), b), f"row {b} {f}")
  reset.reset(panda, dataclasses.replace(spec, seed=spec.seed + 100))  # a second batch of the same size
  assert dr.fn._cache_size() == n_compiled  # no new compile
  jax.eval_shape(jax.jit(dr.batched), *spec.device_args())  # the pure twin nests inside another jit


@pytest.mark.slow  # ~10 s: another scene to build and compile
def test_device_reset_equals_host_loop_humanoid():
  """gr1: its tray/box layouts, two arms and hands, every family in one mixed batch against the host loop."""
  env = envs.Env("gr1", tasks.get_task("tray_to_plate"), backend="c", image_size=SIZE, nthread=1)
  mixed = reset.reset(env, _mixed_spec(FAMILIES, 0.75))
  for b, f in enumerate(FAMILIES):
    _assert_same(_row(mixed, b), _row(_old(env, f, 0.75), b), f"gr1 {f}")


def test_same_start_on_both_backends(panda):
  """Same seeds -> same qpos, ctrl, params, cam_path and setup on the MJX and C backends (MJX in float32)."""
  env_m = envs.Env("panda", panda.task, backend="mjx", image_size=SIZE)
  spec = _mixed_spec(FAMILIES, 0.5)
  (sc, ec, tc), (sm, em, tm) = reset.reset(panda, spec), reset.reset(env_m, spec)
  assert tc == tm
  for name in ("qpos", "ctrl", "cam_path"):
    np.testing.assert_allclose(np.asarray(getattr(sm, name)), getattr(sc, name), rtol=0, atol=1e-6, err_msg=name)
  np.testing.assert_allclose(np.asarray(sm.task.object_qpos), sc.task.object_qpos, rtol=0, atol=1e-6)
  np.testing.assert_array_equal(np.asarray(sm.task.choice), sc.task.choice)
  np.testing.assert_array_equal(np.asarray(sm.success), sc.success)
  for (path, a), (_, b) in zip(jax.tree_util.tree_leaves_with_path(em), jax.tree_util.tree_leaves_with_path(ec),
                               strict=True):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=1e-6, err_msg=jax.tree_util.keystr(path))


def test_keys_and_distractors_match_the_host_versions(panda):
  seeds = np.asarray([0, 7, 2**31 + 5, -3, 2**40 + 9], np.int64)
  fam = np.arange(len(seeds), dtype=np.int32) % len(perturb.FAMILIES)
  spec = reset.EpisodeSpec(seeds, seeds * 3 + 1, fam, np.zeros(len(seeds)))
  keys, raw, f, _ = spec.device_args()
  np.testing.assert_array_equal(keys, experts.seed_keys(seeds))
  np.testing.assert_array_equal(np.asarray(jax.vmap(jax.random.fold_in)(raw, f)),
                                np.asarray(perturb.batch_keys(seeds * 3 + 1, fam)))
  info = reset.scene_info(panda)
  state, _, _ = rollout.start(panda, SEEDS)
  for oq in np.asarray(state.task.object_qpos):
    got = np.asarray(perturb.distractor_mask(oq, info.region_xy))
    assert tuple(got) == _host_reset._distractors(info, oq)


def test_uncovered_choices_and_bad_specs_raise(panda):
  table = reset.for_env(panda).table
  with pytest.raises(ValueError, match="does not cover"):
    table.check(np.asarray([0, len(table.text) - 1]), panda.task)
  with pytest.raises(ValueError, match="family indices"):
    reset.EpisodeSpec(np.zeros(2, np.int64), np.zeros(2, np.int64), np.asarray([0, 9], np.int32), np.zeros(2))
  with pytest.raises(ValueError, match="non-empty"):
    reset.EpisodeSpec.of([])
  with pytest.raises(ValueError, match="instructions for"):
    rollout.start(panda, SEEDS, None, ["only one"])
