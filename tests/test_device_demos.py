"""The device demonstration path (experts/device.py, data/device_generate.py) against the host path.

Tolerance (the slow test): the device path runs MJX in float32, the C
generator C MuJoCo in float64, on the same seeds, layouts, start poses,
plans and noise draws. The first :data:`FIRST` frames agree to float32
rounding (:data:`FIRST_ATOL`); over the episode the two physics drift
apart (contact and solver rounding, float32) and the closed-loop expert
carries the drift into its commands: :data:`ATOL_M` on the anchors,
:data:`ATOL_RAD` on the joint commands, proprioception and Jacobian, over
the frames both have, and the lengths (the step where success settles)
within :data:`LENGTH_TOL` frames. Measured on panda pick_cube, 3 episodes
(one noise-injected), 16 px, 2026-12 (2-core CPU): lengths equal (57-58
frames); first 9 frames anchors <= 5e-7 m, commands <= 5e-6 rad; whole
episode anchors <= 2.0e-3 m, commands <= 2.2e-3 rad, proprio <= 2.5e-3,
J <= 3.7e-3, T_base_cam <= 4e-3; < 1 % of pixels differ.
"""

import os

import numpy as np
import pytest

from ucag_jax.data import device_generate, generate, loader, store
from ucag_jax.data import inspect as insp
from ucag_jax.experts import device

S = 16
ATOL_M = 5e-3
ATOL_RAD = 1e-2
LENGTH_TOL = 2
FIRST = 9  # frames compared tightly
FIRST_ATOL = 1e-5


def test_which_tasks_stay_on_the_host():
  assert device.host_tasks("gr1") == ("handover_object",)
  assert "handover_object" not in device.device_tasks("gr1") and len(device.device_tasks("gr1")) == 3
  for emb in ("panda", "aloha", "human_hand"):
    assert device.host_tasks(emb) == () and device.device_tasks(emb)
  jobs = generate.plan_jobs(("panda", "gr1"), 2, 2)
  dev, host = device_generate.split_jobs(jobs)
  assert {j.task for j in host} == {"handover_object"} and len(dev) + len(host) == len(jobs)
  assert generate._only(jobs, "host") == host and generate._only(jobs, "device") == dev


def _host_attempts(job, outcomes):
  """The attempts run_job makes: (kept, attempted) for the outcome of each attempt in order."""
  kept = attempted = 0
  n = job.batch or job.episodes
  while kept < job.episodes and attempted < generate.MAX_ATTEMPT_FACTOR * job.episodes:
    kept += sum(outcomes[attempted:attempted + n])
    attempted += n
  return kept, attempted


@pytest.mark.parametrize("episodes,batch", [(5, 2), (7, 7), (3, 1), (8, 3)])
def test_rounds_run_the_attempts_the_host_path_runs(episodes, batch):
  rng = np.random.default_rng(episodes * 10 + batch)
  job = generate.Job("panda", "pick_cube", "", 0, episodes, batch=batch)
  for p in (1.0, 0.7, 0.3, 0.0):
    outcomes = list(rng.random(10 * episodes) < p)
    kept = attempted = 0
    while (due := device_generate.batches_due(job, kept, attempted)):
      kept += sum(outcomes[attempted:attempted + due * batch])
      attempted += due * batch
    assert (kept, attempted) == _host_attempts(job, outcomes), p


def test_bad_input_is_refused_clearly(tmp_path):
  with pytest.raises(ValueError, match="host path"):
    device.DeviceExpert("gr1", ("handover_object",))
  with pytest.raises(KeyError, match="no expert plan"):
    device.DeviceExpert("panda", ("lift_tray",))
  with pytest.raises(ValueError, match="device path does not run"):
    device_generate.generate_device(tmp_path, generate.plan_jobs(("gr1",), 1, 1, tasks=("handover_object",)), 4)
  with pytest.raises(ValueError, match="device_batch"):
    device_generate.generate_device(tmp_path, [], 0)
  for argv in (["--device-batch", "0"], ["--device-batch", "4", "--backend", "c"],
               ["--device-batch", "4", "--part", "0/2"], ["--device-batch", "4", "--render-chunk", "0"]):
    with pytest.raises(SystemExit):
      generate.main(["--out", str(tmp_path)] + argv)


def test_run_chunk_checks_its_rows():
  dx = device.DeviceExpert("panda", ("pick_cube",), image_size=S)
  with pytest.raises(ValueError, match=r"\(B,\)"):
    dx.run_chunk([1, 2], [0], [0.0, 0.0])
  with pytest.raises(ValueError, match="task ids"):
    dx.run_chunk([1], [1], [0.0])
  with pytest.raises(ValueError, match="noise"):
    dx.run_chunk([1], [0], [-1.0])
  with pytest.raises(ValueError, match="max_steps"):
    dx.run_chunk([1], [0], [0.0], max_steps=0)


def test_action_noise_is_the_host_paths_stream():
  """run() draws normal(0, σ, 80) per step from default_rng(key); drawn ahead, the same values."""
  from ucag_jax import experts
  dx = device.DeviceExpert("panda", ("pick_cube",), image_size=S)
  seeds = np.array([5, 70_000_000_123])
  z = dx.action_noise(seeds, np.array([0.0, 0.01]), 6)
  assert not z[0].any()
  rng = np.random.default_rng(np.asarray(experts.seed_keys(seeds)[1], np.uint32).tolist())
  host = np.stack([rng.normal(0.0, 0.01, 80) for _ in range(6)])
  np.testing.assert_array_equal(z[1], host[:, dx.arm_slots].astype(np.float32))


@pytest.mark.slow  # ~3 min on a 2-core CPU: the MJX episode loop of the panda scene compiles for minutes
def test_device_shards_equal_the_c_generators_and_load(tmp_path):
  """panda pick_cube, a clean shard of 2 and a noisy shard of 1, random starts: the device path's shards
  against the C generator's shards of the same jobs (same seeds), then read by the store, loader, inspect."""
  mix = generate.Mixture(episodes=3, noisy_share=1 / 3, action_noise_rad=0.005, start_noise_rad=0.2)
  jobs = generate.plan_jobs(("panda",), mix, 8, tasks=("pick_cube",))
  assert sorted((j.variant, j.episodes) for j in jobs) == [("", 2), ("noise", 1)]
  timings = {}
  env_before = {k: os.environ.get(k) for k in ("JAX_PLATFORMS", "XLA_PYTHON_CLIENT_PREALLOCATE")}
  stats = device_generate.generate_device(tmp_path / "dev", jobs, device_batch=8, image_size=S,
                                          progress=False, timings=timings, write_workers=1)
  assert {s["path"] for s in stats} == {"device"} and set(timings) == {"rollout", "render", "write"}
  # The writers started with JAX on the CPU; this process's environment is as it was.
  assert {k: os.environ.get(k) for k in env_before} == env_before
  for j in jobs:
    generate.run_job(j, tmp_path / "c", "c", S, {})
  dev, ref = store.open_dataset(tmp_path / "dev"), store.open_dataset(tmp_path / "c")
  assert not dev.report.skipped and len(dev.episodes) == 3
  by_seed = {e.seed: e for e in ref.episodes}
  matched = 0
  for entry in dev.episodes:
    if entry.seed not in by_seed:
      continue
    a, b = dev.read(entry.id), ref.read(by_seed[entry.seed].id)
    matched += 1
    assert a.meta.instruction == b.meta.instruction and a.meta.named_objects == b.meta.named_objects
    assert abs(a.length - b.length) <= LENGTH_TOL, (a.length, b.length)
    np.testing.assert_allclose(a.qpos[0], b.qpos[0], atol=1e-5)
    np.testing.assert_allclose(a.command[0], b.command[0], atol=1e-5)
    n = min(a.length, b.length)
    for name, tol in (("p0_world", ATOL_M), ("p1_world", ATOL_M), ("command", ATOL_RAD), ("proprio", ATOL_RAD),
                      ("gripper", ATOL_RAD), ("J", ATOL_RAD), ("T_base_cam", ATOL_RAD)):
      x, y = getattr(a, name)[:n], getattr(b, name)[:n]
      np.testing.assert_allclose(x[:FIRST], y[:FIRST], atol=FIRST_ATOL, err_msg=f"{name}, first frames")
      np.testing.assert_allclose(x, y, atol=tol, err_msg=name)
    np.testing.assert_array_equal(np.isinf(a.depth_m[:FIRST]), np.isinf(b.depth_m[:FIRST]))
    assert a.rgb.shape == b.rgb.shape and np.abs(a.rgb[0].astype(int) - b.rgb[0]).max() <= 2
    assert (a.rgb[:n] != b.rgb[:n]).mean() < 0.05
  assert matched >= 2
  # The store reads, resumes, reports, loads and inspects like any other.
  assert all(store.shard_complete(tmp_path / "dev", j.shard) for j in jobs)
  again = device_generate.generate_device(tmp_path / "dev", jobs, device_batch=8, image_size=S, progress=False)
  assert sorted(map(str, again)) == sorted(map(str, stats))  # resumed from disk: nothing made again
  assert "pick_cube (noise)" in generate.report(stats)
  cfg = loader.LoaderConfig(batch_size=2, image_size=S, min_length=4, view_aug_prob=0.0)
  idx = loader.index_store(str(tmp_path / "dev"), cfg)
  assert len(idx.entries) == 3
  batch = loader.Loader(idx, cfg).make_batch([(e, 0) for e in (dev.read(x.id) for x in dev.episodes[:2])],
                                             np.random.default_rng(0))
  assert batch.cmd_mask.any() and batch.g_mask.any()
  res = insp.inspect_path(tmp_path / "dev")
  assert res["episodes"] == 3 and res["labels"]["commands"]["episodes"] == 3
