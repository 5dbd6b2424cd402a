"""Benchmark: the ray-cast renderer (images/s) beside C MuJoCo's ``mj_multiRay``.

Renders S x S images of ``assets/scenes/render_test.xml`` (8 geoms) from its
``front`` camera at batch sizes 1, 4, 16 (vmapped over scene states) on the
default JAX device, in three modes: geom ids only (primary rays), shaded RGB +
depth, and shaded with shadow rays (one more ray per pixel and light). The
baseline is one ``mj_multiRay`` call per image (all pixel rays from the camera
centre, C, single thread), which gives distances and geom ids only, so compare
it with the ``ids`` row. Where OpenGL works (``MUJOCO_GL=egl`` on a GPU
machine), ``mujoco.Renderer`` (rasterised RGB, one context, one thread) is a
second baseline; where it does not, the table says why.

    python experiments/bench_render.py [--size 64] [--batches 1 4 16] [--json out.json]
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

from ucag_jax.sim import render as R

SCENE = pathlib.Path(__file__).resolve().parents[1] / "assets" / "scenes" / "render_test.xml"


def _time(fn, *args, min_time=0.5, max_reps=1000):
  for _ in range(2):  # compile, then one warm call
    jax.block_until_ready(fn(*args))
  reps, t0 = 0, time.perf_counter()
  while True:
    jax.block_until_ready(fn(*args))
    reps += 1
    dt = time.perf_counter() - t0
    if dt >= min_time or reps >= max_reps:
      return dt / reps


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


def main():
  ap = argparse.ArgumentParser()
  ap.add_argument("--size", type=int, default=64)
  ap.add_argument("--batches", type=int, nargs="+", default=[1, 4, 16])
  ap.add_argument("--json", type=str, default=None)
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
      s = _time(f, rm, cfg, xpos_B, xmat_B, T_world_cam, K) / B
      rows.append(dict(mode=mode, batch=B, images_per_s=1 / s, ms_per_image=1e3 * s, ratio_vs_c=c_s / s,
                       compile_s=compile_s))
      gl = f" {gl_s / s:8.3f}" if gl_s else ""
      print(f"{mode:>8} {B:>6} {1 / s:12.1f} {1e3 * s:10.3f} {c_s / s:8.3f} {compile_s:10.2f}{gl}")
  if args.json:
    pathlib.Path(args.json).write_text(json.dumps(dict(size=S, c_multiray_images_per_s=1 / c_s,
                                                    gl_renderer_images_per_s=(1 / gl_s) if gl_s else None, rows=rows), indent=1))


if __name__ == "__main__":
  main()
