"""Loader: masks of every domain, windows past the end, determinism, view augmentation on the gripper.

The simulated data come from the real generator (scripted experts on the C
backend, HDF5 store) at one episode per task, for the single arm and the
human hand: a miniature of the default mixture.
"""

import dataclasses
import os
import subprocess
import sys
import time

import mujoco
import numpy as np
import pytest

#: The loader without the augmentations that move labels or change which frames are drawn.
PLAIN = dict(view_aug_prob=0.0, shift_px=0, decision_prob=0.0, decision_weight=1.0)

from ucag_jax import layout
from ucag_jax.data import generate, loader, schema, store
from ucag_jax.data import views as views_lib

from _episodes import make_episode

S = 32
GRIPPER_GEOMS = ("robot/hand_body", "robot/hand_camera_mount", "robot/left_finger_geom", "robot/left_pad",
                 "robot/right_finger_geom", "robot/right_pad", "robot/link7_geom")


@pytest.fixture(scope="module")
def mixture(tmp_path_factory):
  root = tmp_path_factory.mktemp("mixture")
  stats = generate.generate(root, embodiments=("panda", "human_hand"), episodes=2, per_shard=2, scale=1.0,
                            backend="c", image_size=S, progress=False, tasks=("pick_cube",))
  return root, stats


@pytest.fixture(scope="module")
def mixture_loader(mixture):
  root, _ = mixture
  cfg = loader.LoaderConfig(**PLAIN, batch_size=16, n_views=2, image_size=S, colour_jitter=0.0)
  return loader.Loader(str(root), cfg, seed=3)


def test_generator_counts_and_resumes(mixture):
  root, stats = mixture
  shards = {s["embodiment"] + s["variant"]: s for s in stats}
  assert set(shards) == {"panda", "human_hand", "human_handnodepth"}
  for s in stats:
    assert s["stored"] >= 1 and s["attempted"] >= s["succeeded"] >= s["stored"]
  # Resume: every shard is complete, so nothing is re-run (the statistics come back from disk).
  again = generate.generate(root, embodiments=("panda", "human_hand"), episodes=2, per_shard=2, backend="c",
                            image_size=S, progress=False, tasks=("pick_cube",))
  assert again == stats
  table = generate.report(stats)
  assert "| panda | pick_cube |" in table and "hours" in table


def test_parallel_generators_take_over_unclaimed_shards_and_skip_claimed_ones(tmp_path):
  import fcntl
  kw = dict(embodiments=("panda",), episodes=2, per_shard=1, backend="c", image_size=16, progress=False,
            tasks=("pick_cube",))
  first, second = (j.shard for j in generate.plan_jobs(("panda",), 2, 1, ("pick_cube",)))
  (tmp_path / "claims").mkdir()
  with open(tmp_path / "claims" / f"{first}.lock", "a") as held:  # another generator is making `first`
    fcntl.flock(held.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    stats = generate.generate(tmp_path, part=(1, 2), **kw)  # its own block: `second` only
    assert [s["stored"] for s in stats] == [1]
    assert store.shard_complete(tmp_path, second) and not store.shard_complete(tmp_path, first)
  # The claim is released (as when its process dies): part 1 takes `first` over from part 0's block.
  stats = generate.generate(tmp_path, part=(1, 2), **kw)
  assert store.shard_complete(tmp_path, first) and len(stats) == 2  # its own (from disk) and the one it made
  assert generate.generate(tmp_path, part=(0, 2), **kw) == [stats[1]]  # part 0: its shard is done, by part 1


def test_batch_shapes_and_determinism(mixture_loader):
  b1, b2 = mixture_loader.batch(5), mixture_loader.batch(5)
  schema.check_batch(b1)
  for f in dataclasses.fields(b1):
    np.testing.assert_array_equal(getattr(b1, f.name), getattr(b2, f.name), err_msg=f.name)
  b3 = mixture_loader.batch(6)
  assert not np.array_equal(b1.rgb, b3.rgb)


def test_domain_masks(mixture_loader):
  b = mixture_loader.batch(0)
  for step in range(1, 6):  # enough samples of both domains
    more = mixture_loader.batch(step)
    b = schema.Batch(**{f.name: np.concatenate([getattr(b, f.name), getattr(more, f.name)])
                        for f in dataclasses.fields(b)})
  human = b.domain == schema.domain_index("human")
  arm = b.domain == schema.domain_index("single_arm")
  assert human.any() and arm.any()
  # Human samples: every command slot masked, no geometry for the translator.
  assert not b.cmd_mask[human].any() and not b.slot_mask[human].any() and not b.geo_valid[human].any()
  assert not b.proprio_mask[human].any()
  # Single arm: exactly the single-arm blocks of commands, the left-arm block of motion.
  want = layout.command_mask("panda")
  assert (b.slot_mask[arm] == want).all()
  # The hand map the analytic prior uses: the panda's finger (slot 20) opens to 0.04 m; none for the human.
  hand = layout.CMD_BLOCKS["left_hand"].start
  assert (b.hand_open[arm][:, hand] == np.float32(0.04)).all() and not b.hand_closed[arm].any()
  assert not b.hand_open[human].any() and not b.hand_open[arm][:, ~want].any()
  assert not b.cmd_mask[arm][..., ~want].any() and b.cmd_mask[arm][..., want].any()
  right = slice(layout.BLOCK, 2 * layout.BLOCK)
  assert not b.g_mask[arm][..., right].any() and b.g_mask[arm][..., :9].any()
  # Fixed cameras (the single arm's front view): the camera block is masked; the human's
  # egocentric camera moves, so its camera block is supervised.
  cam = slice(2 * layout.BLOCK, 3 * layout.BLOCK)
  assert not b.g_mask[arm][..., cam].any()
  assert b.g_mask[human][..., cam][..., :9].any()
  assert (b.g[~b.g_mask] == 0).all() and (b.cmd[~b.cmd_mask] == 0).all()


def test_padded_steps_past_the_end_are_masked():
  ep = make_episode(T=12, K=2, S=16)
  cfg = loader.LoaderConfig(**PLAIN, batch_size=2, n_views=2, image_size=16, horizon=30, colour_jitter=0.0, min_length=4)
  ld = loader.Loader(loader.index_episodes([ep], cfg), cfg)
  b = ld.make_batch([(ep, 0), (ep, 11)], np.random.default_rng(0))
  # From t = 0: rows h-1 for h = 1..11 exist (frames 1..11); from t = 11 nothing does.
  assert b.g_mask[0, :11, :9].all() and not b.g_mask[0, 11:].any()
  assert not b.g_mask[1].any()
  # Commands: row h is the target sent at t + h, so rows 0..11 exist from t = 0 and row 0 from t = 11.
  assert b.cmd_mask[0, :12][:, ep.command_mask].all() and not b.cmd_mask[0, 12:].any()
  assert b.cmd_mask[1, 0][ep.command_mask].all() and not b.cmd_mask[1, 1:].any()
  np.testing.assert_allclose(b.cmd[0, :12][:, ep.command_mask], ep.command[:12][:, ep.command_mask])
  # A padding sample (batch_size 2, one sample given) is fully masked.
  b1 = ld.make_batch([(ep, 3)], np.random.default_rng(0))
  assert not b1.sample_valid[1] and not b1.g_mask[1].any() and not b1.view_mask[1].any()


def test_exclusions_are_counted_and_named():
  good = make_episode(T=12)
  short = make_episode(T=3, seed=1)
  failed = make_episode(T=12, seed=2)
  failed = failed.replace(meta=dataclasses.replace(failed.meta, success=False))
  bad = make_episode(T=12, seed=3)
  bad = bad.replace(proprio=bad.proprio[:, :40])  # wrong shape
  cfg = loader.LoaderConfig(**PLAIN, batch_size=2, image_size=16, min_length=8)
  index = loader.index_episodes([good, short, failed, bad], cfg)
  assert len(index.entries) == 1
  assert index.excluded == {"too_short": 1, "failed": 1, "unreadable": 1}
  assert "mem/3" in index.excluded_names["unreadable"]
  assert "excluded (too_short): 1" in index.summary()
  with pytest.raises(ValueError, match="no usable episodes"):
    loader.Loader(loader.index_episodes([short], cfg), cfg)


def test_corrupt_shard_is_skipped_and_counted(mixture, tmp_path):
  root, _ = mixture
  import shutil
  copy = tmp_path / "copy"
  shutil.copytree(root, copy)
  victim = sorted(copy.glob("*.h5"))[0]
  with open(victim, "r+b") as f:
    f.seek(100)
    f.write(b"\x00garbage" * 64)
  cfg = loader.LoaderConfig(**PLAIN, batch_size=4, image_size=S)
  with pytest.warns(UserWarning):
    index = loader.index_store(str(copy), cfg)
  assert sum(n for r, n in index.excluded.items() if r.startswith("unreadable")) == 1
  assert any(victim.name in n for names in index.excluded_names.values() for n in names)
  assert index.entries  # the other shards still load


def _episode(root, embodiment):
  ds = store.open_dataset(root)
  entry = next(e for e in ds.episodes if e.embodiment == embodiment)
  return ds.read(entry)


def test_view_augmentation_labels_land_on_the_gripper(mixture):
  """Re-sampled camera: the re-rendered image is that camera's, and p0/p1 project onto the gripper."""
  root, _ = mixture
  ep = _episode(root, "panda")
  cfg = loader.LoaderConfig(**{**PLAIN, "view_aug_prob": 1.0}, batch_size=8, n_views=2, image_size=64, colour_jitter=0.0,
                            view_aug_shift_m=0.03, view_aug_rot_rad=0.05)
  ld = loader.Loader(loader.index_episodes([ep], cfg), cfg, seed=0)
  rnd = views_lib.scene_renderer("panda", 64)
  m = rnd.model
  gid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)
  grip_ids = {gid(n) for n in GRIPPER_GEOMS}
  fingers = [[gid(f"robot/{side}_finger_geom"), gid(f"robot/{side}_pad")] for side in ("left", "right")]
  ts = np.linspace(0, ep.length - 1, 8).astype(int)
  b = ld.make_batch([(ep, int(t)) for t in ts], np.random.default_rng(1))
  checked = 0
  for i, t in enumerate(ts):
    T_world_base = ep.T_world_cam[t, 0].astype(np.float64) @ np.linalg.inv(ep.T_base_cam[t, 0].astype(np.float64))
    T_new = T_world_base @ b.T_base_cam[i].astype(np.float64)
    assert not np.allclose(T_new, ep.T_world_cam[t, 0], atol=1e-4)  # the camera did move
    K64 = ep.K[t, 0] * (64 / ep.meta.image_size)
    K64[2, 2] = 1.0
    rgb, depth = rnd.render(ep.qpos[t:t + 1], T_new[None], K64[None], None if ep.mocap_pos is None else
                        ep.mocap_pos[t:t + 1], None if ep.mocap_quat is None else ep.mocap_quat[t:t + 1])
    assert np.abs(rgb[0].astype(int) - b.rgb[i, 0].astype(int)).max() <= 1  # float32 rounding at most
    ids = rnd.geom_ids(ep.qpos[t:t + 1], T_new[None], K64[None])[0]
    jj, ii = np.meshgrid(np.arange(64) + 0.5, np.arange(64) + 0.5)  # pixel centres (u, v)
    # p1 (grasp centre) sits midway between the fingers: the midpoint of the two fingers'
    # pixel centroids in the re-rendered image is where it appears.
    if b.anchor_px_mask[i, 0, 0, 1]:
      left = np.isin(ids, fingers[0])
      right = np.isin(ids, fingers[1])
      if left.sum() >= 2 and right.sum() >= 2:
        mid = 0.5 * np.array([jj[left].mean() + jj[right].mean(), ii[left].mean() + ii[right].mean()])
        err_px = np.hypot(*(mid - b.anchor_px[i, 0, 0, 1] * 64))
        assert err_px <= 1.5, f"frame {t}: p1 is {err_px:.2f} px from the fingers' midpoint"
        checked += 1
    # p0 (wrist) lies inside the wrist/hand geoms: one of them is within 1.5 px of its pixel.
    if b.anchor_px_mask[i, 0, 0, 0]:
      u, v = b.anchor_px[i, 0, 0, 0] * 64
      near = (jj - u) ** 2 + (ii - v) ** 2 <= 1.5 ** 2
      z_m = (np.linalg.inv(T_new) @ np.append(ep.p0_world[t, 0].astype(np.float64), 1.0))[2]
      if depth[0][near].max() >= z_m - 0.06:  # not hidden behind another part of the arm
        assert set(ids[near].tolist()) & grip_ids, f"frame {t}: no wrist/hand geom within 1.5 px of p0"
        checked += 1
  assert checked >= 6


_DEVICE_BATCH_SCRIPT = r"""
import sys, dataclasses
import numpy as np, jax
sys.path.insert(0, "tests")
from _episodes import make_episode
from ucag_jax.data import loader
assert jax.device_count() == 4, jax.devices()
PLAIN = dict(view_aug_prob=0.0, shift_px=0, decision_prob=0.0, decision_weight=1.0)
cfg = loader.LoaderConfig(**PLAIN, batch_size=8, n_views=2, image_size=16, colour_jitter=0.0, min_length=4)
ld = loader.Loader(loader.index_episodes([make_episode(T=12, K=2, S=16)], cfg), cfg, seed=1)
host, dev = ld.batch(3), ld.device_batch(3)
for f in dataclasses.fields(host):
  x = getattr(dev, f.name)
  assert len(x.sharding.device_set) == 4, f.name
  np.testing.assert_array_equal(np.asarray(x), getattr(host, f.name), err_msg=f.name)
try:
  loader.Loader(ld.index, dataclasses.replace(cfg, batch_size=6), seed=1).device_batch(0)
except ValueError as e:
  assert "divisible" in str(e)
else:
  raise AssertionError("batch 6 over 4 devices must fail")
print("ok")
"""


def test_device_batch_is_sharded_over_devices():
  """On 4 forced host devices the batch axis is split over all of them, values unchanged."""
  import os
  import subprocess
  import sys
  env = dict(os.environ, JAX_PLATFORMS="cpu",
             XLA_FLAGS="--xla_force_host_platform_device_count=4 --xla_cpu_use_fusion_emitters=false")
  out = subprocess.run([sys.executable, "-c", _DEVICE_BATCH_SCRIPT], env=env, capture_output=True, text=True,
                       timeout=300, cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
  assert out.returncode == 0 and out.stdout.strip().endswith("ok"), out.stderr[-2000:]


def test_parallel_loader_gives_the_same_batches(mixture):
  """Worker processes build exactly ``Loader.batch(step)``, in order and out of order."""
  from ucag_jax.data import prefetch
  root, _ = mixture
  cfg = loader.LoaderConfig(**PLAIN, batch_size=8, n_views=2, image_size=S)
  ref = loader.Loader(str(root), cfg, seed=5)
  with prefetch.ParallelLoader(str(root), cfg, seed=5, workers=2, ahead=3) as par:
    assert par.n_episodes == ref.n_episodes and par.stats["workers"] == 2
    for step in (0, 1, 2, 7, 3):  # 7 then 3: random access drops what was scheduled
      got, want = par.batch(step), ref.batch(step)
      for f in dataclasses.fields(want):
        np.testing.assert_array_equal(getattr(got, f.name), getattr(want, f.name), err_msg=f"{f.name} @ {step}")
  with pytest.raises(ValueError, match="workers >= 1"):
    prefetch.ParallelLoader(str(root), cfg, workers=0)


def test_generator_parts_cover_every_shard_once(mixture):
  from ucag_jax import _parts
  jobs = generate.plan_jobs(("panda", "human_hand", "aloha"), 5, 2)
  for n in (1, 3, 7, len(jobs) + 2):
    parts = [_parts.block(jobs, i, n) for i in range(n)]
    assert sum(parts, []) == jobs and max(map(len, parts)) - min(map(len, parts)) <= 1
    for i in range(n):  # its own block first, then every other shard once, from the end
      order = _parts.steal_order(jobs, i, n)
      assert order[:len(parts[i])] == parts[i] and sorted(map(jobs.index, order)) == list(range(len(jobs)))
      rest = [jobs.index(j) for j in order[len(parts[i]):]]
      assert rest == sorted(rest, reverse=True)
  with pytest.raises(ValueError, match="0 <= i < n"):
    _parts.block(jobs, 3, 3)
  assert _parts.parse("2/5") == (2, 5)
  for bad in ("2", "5/5", "a/b"):
    with pytest.raises(ValueError, match="part"):
      _parts.parse(bad)
  root, stats = mixture  # --report reads the same statistics back from disk
  got, missing = generate.on_disk(root, ("panda", "human_hand"), 2, 2, tasks=("pick_cube",))
  assert got == stats and missing == []
  got, missing = generate.on_disk(root, ("panda",), 4, 2, tasks=("pick_cube",))
  assert missing == ["panda__pick_cube__001.h5"]


def test_the_episode_cache_is_bounded_in_megabytes(mixture):
  """``cache_mb`` evicts least recently used episodes once their decoded arrays pass the bound."""
  root, _ = mixture
  cfg = loader.LoaderConfig(**PLAIN, batch_size=4, n_views=2, image_size=S)
  ld = loader.Loader(str(root), cfg, seed=0)
  one = loader._nbytes(ld.episode(0))
  assert one > 0 and ld._cache_bytes == one
  limit = 1.5 * one
  small = loader.Loader(str(root), dataclasses.replace(cfg, cache_mb=limit / 2**20), seed=0)
  sizes = []
  for i in range(small.n_episodes):
    sizes.append(loader._nbytes(small.episode(i)))
    assert list(small._cache)[-1] == i  # the episode read last always stays
    assert small._cache_bytes == sum(loader._nbytes(e) for e in small._cache.values())
    assert len(small._cache) == 1 or small._cache_bytes <= limit
  assert len(small._cache) < small.n_episodes and small.n_episodes >= 3
  with pytest.raises(ValueError, match="cache_mb"):
    loader.LoaderConfig(cache_mb=-1)


def test_a_loader_worker_exits_when_its_parent_is_killed(mixture, tmp_path):
  """A training run killed with SIGKILL leaves no ParallelLoader worker behind (they exit within ~1 s)."""
  root, _ = mixture
  pids = tmp_path / "pids"
  code = f"""
import os, sys
sys.path.insert(0, {os.path.dirname(os.path.abspath(__file__))!r})
from _loader_child import start
start({str(root)!r}, {str(pids)!r}, {S})
"""
  child = subprocess.Popen([sys.executable, "-c", code], env={**os.environ, "JAX_PLATFORMS": "cpu"},
                           cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
  deadline = time.time() + 240
  while not (pids.exists() and pids.read_text().endswith("\n")) and time.time() < deadline:
    assert child.poll() is None, "the child failed before starting its workers"
    time.sleep(0.5)
  workers = [int(p) for p in pids.read_text().split()]
  assert workers and all(_alive(p) for p in workers)
  child.kill()
  child.wait()
  deadline = time.time() + 20
  while any(_alive(p) for p in workers) and time.time() < deadline:
    time.sleep(0.2)
  left = [p for p in workers if _alive(p)]
  for p in left:  # do not leave them holding memory after a failure
    os.kill(p, 9)
  assert not left, "loader workers outlived their killed parent"


def _alive(pid: int) -> bool:
  try:
    with open(f"/proc/{pid}/stat") as f:
      return f.read().split()[2] != "Z"  # a zombie has exited
  except FileNotFoundError:
    return False


def test_store_loader_reads_one_frame_a_sample_and_gives_the_whole_episode_batches(mixture):
  """A store episode is cached without its images and each sample reads its own frame's views; the
  batches equal those of a loader over the same episodes read whole (augmentations on)."""
  root, _ = mixture
  cfg = loader.LoaderConfig(batch_size=8, n_views=2, image_size=S)
  lazy = loader.Loader(str(root), cfg, seed=5)
  ds = store.open_dataset(root)
  whole = loader.Loader(loader.index_episodes([ds.read(e) for e in ds.episodes], cfg), cfg, seed=5)
  assert lazy.n_episodes == whole.n_episodes
  for step in (0, 3, 7):
    a, b = lazy.batch(step), whole.batch(step)
    for k, v in vars(a).items():
      np.testing.assert_array_equal(v, getattr(b, k), err_msg=k)
  cached = list(lazy._cache.values())
  assert cached and all(ep.rgb is None and ep.depth_m is None for ep in cached)
  full = sum(loader._nbytes(ep) for ep in whole._cache.values())
  assert lazy._cache_bytes < 0.5 * full  # images are most of an episode's bytes


def test_background_randomisation_changes_only_table_floor_and_sky_pixels(mixture):
  """``background_aug_prob``: the table and floor get new colours and a pattern in image space; every
  other pixel and every label is the plain batch's; off (the default), the batch is the plain one."""
  root, _ = mixture
  plain = dict(PLAIN, colour_jitter=0.0, paraphrase_prob=0.0)
  cfg = loader.LoaderConfig(**plain, batch_size=4, n_views=2, image_size=S)
  aug = loader.Loader(str(root), dataclasses.replace(cfg, background_aug_prob=1.0), seed=2)
  ref = loader.Loader(str(root), cfg, seed=2)
  a, b = aug.batch(0), ref.batch(0)
  for k, v in vars(b).items():
    if k != "rgb":
      np.testing.assert_array_equal(getattr(a, k), v, err_msg=k)
  picks = ref.draw(np.random.default_rng([2, 0]), 4)
  sim = [n for n, (i, _) in enumerate(picks) if ref.episode(i).qpos is not None]
  assert sim, "the mixture has simulated episodes"
  for n in sim:
    i, t = picks[n]
    ep = ref.episode(i)
    t = min(t, ep.length - 1)
    rnd = views_lib.scene_renderer(ep.meta.embodiment, S)
    for k in range(2):
      K = ep.K[t, k] * (S / ep.meta.image_size)
      K[2, 2] = 1.0
      ids = rnd.geom_ids(ep.qpos[t:t + 1], ep.T_world_cam[t, k:k + 1], K[None])[0]
      bg = np.isin(ids, rnd.background_geom_ids)
      changed = (a.rgb[n, k] != b.rgb[n, k]).any(-1)
      assert not (changed & ~bg).any()  # the robot, the objects: untouched
      assert changed[bg].mean() > 0.2  # the table and floor: most pixels changed
  np.testing.assert_array_equal(loader.Loader(str(root), dataclasses.replace(cfg, background_aug_prob=0.0),
                                              seed=2).batch(0).rgb, b.rgb)
