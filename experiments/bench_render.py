"""Benchmark: the ray-cast renderer (images/s) beside C MuJoCo's ``mj_multiRay``, and culled against exhaustive.

Renders S x S images of ``assets/scenes/render_test.xml`` (8 geoms) from its
``front`` camera at batch sizes 1, 4, 16 (vmapped over scene states) on the
default JAX device, in three modes: geom ids only (primary rays), shaded RGB +
depth, and shaded with shadow rays (one more ray per pixel and light). The
baseline is one ``mj_multiRay`` call per image (all pixel rays from the camera
centre, C, single thread), which gives distances and geom ids only, so compare
it with the ``ids`` row. Where OpenGL works (``MUJOCO_GL=egl`` on a GPU
machine), ``mujoco.Renderer`` (rasterised RGB, one context, one thread) is a
second baseline; where it does not, the table says why.

The second table puts the culled renderer (the default) beside the exhaustive
one (``RenderConfig(cull=False)``, every ray against every geom: the renderer
before culling) in the same run, on every robot family's table scene through
``envs.Env`` (C backend; random layouts and start poses) and the test scene:
both model views of each environment, vmapped over views and a batch of
environments, jitted; compile time (lower + compile) apart, then the warm
call timed with ``block_until_ready``; ``temp MB`` is XLA's temporary buffer
size for the whole batch (``compiled.memory_analysis()``).

    python experiments/bench_render.py [--size 64] [--batches 1 4 16] [--json out.json]
        [--compare-batches 16 64] [--compare-scenes render_test panda aloha gr1 human_hand]
        [--compare-modes rgbd shadows]
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import platform
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from ucag_jax.sim import envs
from ucag_jax.sim import render as R
from ucag_jax.sim import tasks

import _timing  # experiments/_timing.py (this script's folder is on sys.path)

SCENE = pathlib.Path(__file__).resolve().parents[1] / "assets" / "scenes" / "render_test.xml"
#: A task per robot family's scene (any task of the family gives its layouts).
SCENE_TASKS = {"panda": "pick_cube", "aloha": "handover_block", "gr1": "tray_to_plate", "human_hand": "stack_cubes"}


def _mj_multiray_seconds(m, d, cam_id, size, min_time=0.5):
  f = 0.5 * size / np.tan(0.5 * np.deg2rad(m.cam_fovy[cam_id]))
  c = (np.arange(size) + 0.5 - 0.5 * size) / f
  x, y = np.meshgrid(c, c, indexing="xy")
  vec = (np.stack([x, -y, -np.ones_like(x)], -1).reshape(-1, 3) @ d.cam_xmat[cam_id].reshape(3, 3).T).reshape(-1)
  n = size * size
  gid, dist = np.zeros(n, np.int32), np.zeros(n)
  reps, t0 = 0, time.perf_counter()
  while True:
    mujoco.mj_multiRay(m, d, d.cam_xpos[cam_id], vec, None, 1, -1, gid, dist, None, n, np.inf)
    reps += 1
    dt = time.perf_counter() - t0
    if dt >= min_time:
      return dt / reps


def _mj_renderer_seconds(m, d, size, min_time=0.5):
  """Seconds per RGB image of ``mujoco.Renderer``, or the reason it cannot run."""
  try:
    r = mujoco.Renderer(m, size, size)
  except Exception as e:  # no GL context: report, do not fail the benchmark
    return None, f"{type(e).__name__}: {str(e).splitlines()[0][:80]}"
  try:
    for _ in range(3):
      r.update_scene(d, camera=0)
      r.render()
    reps, t0 = 0, time.perf_counter()
    while True:
      r.update_scene(d, camera=0)
      r.render()
      reps += 1
      dt = time.perf_counter() - t0
      if dt >= min_time:
        return dt / reps, ""
  finally:
    r.close()


def _scene_batch(name, B, S, seed=0):
  """``rm, geom_xpos (B, G, 3), geom_xmat (B, G, 3, 3), T_world_cam (B, V, 4, 4), K (B, V, 3, 3)``, G geoms."""
  if name == "render_test":
    m = mujoco.MjModel.from_xml_path(str(SCENE))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    rm = R.RenderModel.from_mujoco(m)
    xpos, xmat = R.poses_from_mjdata(d)
    key = jax.random.PRNGKey(seed)
    gx = xpos + 0.01 * jax.random.uniform(key, (B, *xpos.shape), minval=-1.0)
    gm = jnp.broadcast_to(xmat, (B, *xmat.shape))
    cams = range(m.ncam)
    T = jnp.stack([R.camera_pose(d.cam_xpos[c], d.cam_xmat[c]) for c in cams])
    T = jnp.broadcast_to(T, (B, *T.shape))
  else:
    env = envs.Env(name, tasks.get_task(SCENE_TASKS[name]), backend="c", image_size=S)
    keys = jax.random.split(jax.random.PRNGKey(seed), B)
    params, qpos, cam_path = jax.jit(jax.vmap(env.initial))(keys)
    ctrl = jnp.broadcast_to(jnp.asarray(env.scene.home_ctrl, jnp.float32), (B, env.model.nu))
    qpos, ctrl = jax.jit(jax.vmap(lambda k, q, c: env.start_pose(k, q, c, 0.3)))(keys, qpos, ctrl)
    gx, gm, cx, cm = (jnp.asarray(np.asarray(x, np.float32)) for x in env.poses(env.reset_from(params, qpos,
                                                                                                cam_path, ctrl)))
    rm, m, cams = env.render_model, env.model, [int(c) for c in env.camera_ids]
    T = jax.vmap(jax.vmap(R.camera_pose))(cx[:, cams], cm[:, cams])
  K = jnp.stack([R.camera_intrinsics(rm, c, S) for c in cams])
  return rm, m.ngeom, gx, gm, T, jnp.broadcast_to(K, (B, *K.shape))


def _best_seconds(fns, args, reps=3, min_time=0.4):
  """Seconds a call of each compiled fn, best of ``reps`` rounds that alternate between them."""
  best = [float("inf")] * len(fns)
  for fn in fns:
    jax.block_until_ready(fn(*args))  # warm
  for _ in range(reps):
    for i, fn in enumerate(fns):
      n, t0 = 0, time.perf_counter()
      while True:
        jax.block_until_ready(fn(*args))
        n += 1
        dt = time.perf_counter() - t0
        if dt >= min_time:
          break
      best[i] = min(best[i], dt / n)
  return best


def _compare(args):
  """Culled against exhaustive, same scenes and states, same run. Returns the rows."""
  S = args.size
  print(f"\nculled (default) vs exhaustive (cull=False), {S}x{S}, every model view; ms/image = call / (B x views), "
        f"best of 3 alternating rounds; load average at start {os.getloadavg()[0]:.1f}")
  print(f"{'scene':>11} {'G':>3} {'mode':>8} {'B':>4} {'old ms/img':>10} {'new ms/img':>10} {'speed-up':>8} "
        f"{'old compile':>11} {'new compile':>11} {'old temp MB':>11} {'new temp MB':>11}")
  rows = []
  for name in args.compare_scenes:
    for B in args.compare_batches:
      rm, G, gx, gm, T, K = _scene_batch(name, B, S)
      V = T.shape[1]
      for mode in args.compare_modes:
        row = dict(scene=name, ngeom=G, mode=mode, batch=B, views=V)
        compiled = {}
        for tag, cull in (("old", False), ("new", True)):
          cfg = R.RenderConfig(size=S, shadows=mode == "shadows", cull=cull)
          fn = jax.jit(jax.vmap(jax.vmap(lambda gx, gm, T, K, cfg=cfg: R.render(rm, cfg, gx, gm, T, K),
                                         in_axes=(None, None, 0, 0))))
          t0 = time.perf_counter()
          compiled[tag] = fn.lower(gx, gm, T, K).compile()
          row[f"{tag}_compile_s"] = time.perf_counter() - t0
          mem = compiled[tag].memory_analysis()
          row[f"{tag}_temp_mb"] = (mem.temp_size_in_bytes / 1e6) if mem is not None else float("nan")
        old_s, new_s = _best_seconds([compiled["old"], compiled["new"]], (gx, gm, T, K))
        row["old_ms_per_image"], row["new_ms_per_image"] = 1e3 * old_s / (B * V), 1e3 * new_s / (B * V)
        a, b = (compiled[tag](gx, gm, T, K) for tag in ("old", "new"))
        row["ids_equal"] = bool(np.array_equal(np.asarray(a.geom_id), np.asarray(b.geom_id)))
        fin = np.isfinite(np.asarray(a.depth_m))
        row["max_depth_diff_m"] = float(np.max(np.abs(np.asarray(a.depth_m)[fin] - np.asarray(b.depth_m)[fin]),
                                               initial=0.0))
        row["max_rgb_diff"] = int(np.abs(np.asarray(a.rgb, int) - np.asarray(b.rgb, int)).max())
        row["speedup"] = row["old_ms_per_image"] / row["new_ms_per_image"]
        rows.append(row)
        print(f"{name:>11} {G:>3} {mode:>8} {B:>4} {row['old_ms_per_image']:10.3f} {row['new_ms_per_image']:10.3f} "
              f"{row['speedup']:7.2f}x {row['old_compile_s']:10.1f}s {row['new_compile_s']:10.1f}s "
              f"{row['old_temp_mb']:11.1f} {row['new_temp_mb']:11.1f}"
              + ("  same images" if row["ids_equal"] and row["max_rgb_diff"] == 0 else
                 f"  DIFFER: ids_equal={row['ids_equal']} rgb<={row['max_rgb_diff']}")
              + f" (depth diff <= {row['max_depth_diff_m']:.1e} m)", flush=True)
  print(f"load average at end {os.getloadavg()[0]:.1f}")
  return rows


def main():
  ap = argparse.ArgumentParser()
  ap.add_argument("--size", type=int, default=64)
  ap.add_argument("--batches", type=int, nargs="+", default=[1, 4, 16])
  ap.add_argument("--json", type=str, default=None)
  ap.add_argument("--compare-batches", type=int, nargs="*", default=[16, 64])
  ap.add_argument("--compare-scenes", nargs="*", default=["render_test", *SCENE_TASKS])
  ap.add_argument("--compare-modes", nargs="*", default=["rgbd", "shadows"], choices=["rgbd", "shadows"])
  args = ap.parse_args()
  S = args.size

  m = mujoco.MjModel.from_xml_path(str(SCENE))
  d = mujoco.MjData(m)
  mujoco.mj_forward(m, d)
  rm = R.RenderModel.from_mujoco(m)
  xpos, xmat = R.poses_from_mjdata(d)
  T_world_cam = R.camera_pose(d.cam_xpos[0], d.cam_xmat[0])
  K = R.camera_intrinsics(rm, 0, S)
  key = jax.random.PRNGKey(0)

  c_s = _mj_multiray_seconds(m, d, 0, S)
  print(f"device: {jax.devices()[0].device_kind} ({platform.processor() or platform.machine()}), "
        f"jax {jax.__version__}, mujoco {mujoco.__version__}, {S}x{S}, {m.ngeom} geoms, {m.nlight} light")
  print(f"C mj_multiRay (ids + distance), 1 thread: {1 / c_s:10.1f} images/s ({1e3 * c_s:.3f} ms/image)")
  gl_s, why = _mj_renderer_seconds(m, d, S)
  if gl_s is None:
    print(f"mujoco.Renderer (OpenGL, MUJOCO_GL={os.environ.get('MUJOCO_GL', 'unset')}): unavailable ({why})")
  else:
    print(f"mujoco.Renderer (OpenGL RGB, MUJOCO_GL={os.environ.get('MUJOCO_GL', 'unset')}), 1 thread: "
          f"{1 / gl_s:10.1f} images/s ({1e3 * gl_s:.3f} ms/image)")
  print(f"{'mode':>8} {'batch':>6} {'images/s':>12} {'ms/image':>10} {'vs C':>8} {'compile s':>10}" + (f" {'vs GL':>8}" if gl_s else ""))

  rows = []
  modes = {
      "ids": (R.render_geom_ids, R.RenderConfig(size=S)),
      "rgbd": (R.render, R.RenderConfig(size=S)),
      "shadows": (R.render, R.RenderConfig(size=S, shadows=True)),
  }
  for mode, (fn, cfg) in modes.items():
    for B in args.batches:
      # B distinct scene states: every geom jittered by up to 1 cm.
      xpos_B = xpos + 0.01 * jax.random.uniform(jax.random.fold_in(key, B), (B, *xpos.shape), minval=-1.0)
      xmat_B = jnp.broadcast_to(xmat, (B, *xmat.shape))
      f = jax.jit(jax.vmap(fn, in_axes=(None, None, 0, 0, None, None)))
      t0 = time.perf_counter()
      jax.block_until_ready(f(rm, cfg, xpos_B, xmat_B, T_world_cam, K))
      compile_s = time.perf_counter() - t0
      s = _timing.seconds_per_call(f, rm, cfg, xpos_B, xmat_B, T_world_cam, K, max_reps=1000, warm=2) / B  # compile + 1 warm
      rows.append(dict(mode=mode, batch=B, images_per_s=1 / s, ms_per_image=1e3 * s, ratio_vs_c=c_s / s,
                       compile_s=compile_s))
      gl = f" {gl_s / s:8.3f}" if gl_s else ""
      print(f"{mode:>8} {B:>6} {1 / s:12.1f} {1e3 * s:10.3f} {c_s / s:8.3f} {compile_s:10.2f}{gl}")
  compare = _compare(args) if args.compare_batches and args.compare_scenes else []
  if args.json:
    pathlib.Path(args.json).write_text(json.dumps(dict(size=S, c_multiray_images_per_s=1 / c_s,
                                                    gl_renderer_images_per_s=(1 / gl_s) if gl_s else None, rows=rows,
                                                    compare=compare), indent=1))


if __name__ == "__main__":
  main()
