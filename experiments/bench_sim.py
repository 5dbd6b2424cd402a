"""Benchmark: simulation budgets per scene, MJX vs C MuJoCo in the same run.

For each scene: the compile time of one jitted (vmapped) control step, physics
steps/s at several batch sizes on the chosen backend(s), C MuJoCo
(``mujoco.rollout`` over the same batch, all host threads) as the baseline,
and rendered 64×64 images/s through ``Env.observe`` (every view of the scene,
with anchors and Jacobians).

    python experiments/bench_sim.py --backend mjx --batches 1,1024,16384   # GPU
    python experiments/bench_sim.py --backend c --batches 1,8,64           # CPU

A control step is ``N_SUBSTEPS`` physics steps; rates below count physics steps.
"""

from __future__ import annotations

import argparse
import os
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from ucag_jax import layout
from ucag_jax.sim import envs, scenes
from ucag_jax.sim.view import HomeTask  # objects at home, never succeeds


def _block(x):
  return jax.block_until_ready(x)


def bench_scene(name, backend, batches, steps, render_max):
  env = envs.Env(name, HomeTask(), backend=backend, image_size=64)
  rows = []
  mask = np.broadcast_to(layout.command_mask(name), (1, 80))
  for B in batches:
    keys = jax.random.split(jax.random.PRNGKey(0), B)
    t0 = time.perf_counter()
    s = env.reset_batch(keys)
    cmd = np.asarray(s.ctrl)[:, env.slot_act]  # hold the home targets
    cmd = np.where(np.broadcast_to(env.slot_has_act, (B, 80)), cmd, 0.0)
    m = np.broadcast_to(mask, (B, 80))
    if backend == "mjx":
      cmd, m = jnp.asarray(cmd, jnp.float32), jnp.asarray(m)
    s = env.step_batch(s, cmd, m)
    _block(s.qpos)
    compile_s = time.perf_counter() - t0
    s = env.step_batch(s, cmd, m)
    _block(s.qpos)
    t0 = time.perf_counter()
    for _ in range(steps):
      s = env.step_batch(s, cmd, m)
    _block(s.qpos)
    dt = time.perf_counter() - t0
    phys = B * steps * envs.N_SUBSTEPS / dt
    img = float("nan")
    if B <= render_max:
      o = env.observe(s)
      _block(o.rgb)
      t0 = time.perf_counter()
      o = env.observe(s)
      _block(o.rgb)
      img = B * len(env.scene.cameras) / (time.perf_counter() - t0)
    rows.append((B, compile_s, phys, img))
    assert np.all(np.isfinite(np.asarray(s.qpos))), "NaN in the benchmark rollout"
  return env, rows


def c_baseline(env, B, steps):
  """mujoco.rollout over B environments, all host threads: physics steps/s."""
  from mujoco import rollout
  m = env.model
  datas = [mujoco.MjData(m) for _ in range(os.cpu_count() or 1)]
  d = env.scene.make_data()
  st = np.zeros(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS))
  mujoco.mj_getState(m, d, st, mujoco.mjtState.mjSTATE_FULLPHYSICS)
  init = np.tile(st, (B, 1))
  ctrl = np.tile(env.scene.home_ctrl, (B, steps * envs.N_SUBSTEPS, 1))
  rollout.rollout(m, datas, init[:1], ctrl[:1, :10])
  t0 = time.perf_counter()
  rollout.rollout(m, datas, init, ctrl)
  return B * steps * envs.N_SUBSTEPS / (time.perf_counter() - t0)


def main():
  ap = argparse.ArgumentParser()
  ap.add_argument("--backend", default=None, help="mjx | c (default: from the JAX device)")
  ap.add_argument("--scenes", default="panda,aloha,gr1,human_hand")
  ap.add_argument("--batches", default="1,8,64")
  ap.add_argument("--steps", type=int, default=5, help="timed control steps per batch size")
  ap.add_argument("--render-max", type=int, default=4096, help="largest batch that is rendered")
  args = ap.parse_args()
  backend = args.backend or envs.default_backend()
  dev = jax.devices()[0]
  print(f"# bench_sim  backend={backend}  device={dev.device_kind} ({dev.platform})  jax={jax.__version__}  "
        f"mujoco={mujoco.__version__}  host threads={os.cpu_count()}  control {envs.CONTROL_HZ:g} Hz x "
        f"{envs.N_SUBSTEPS} substeps, timestep {scenes.TIMESTEP} s")
  print("\n| scene | B | first step (compile) s | physics steps/s | C rollout steps/s | ratio | images/s (64×64, all views) |")
  print("|---|---|---|---|---|---|---|")
  for name in args.scenes.split(","):
    env, rows = bench_scene(name, backend, [int(b) for b in args.batches.split(",")], args.steps,
                            args.render_max)
    for B, comp, phys, img in rows:
      c = c_baseline(env, B, args.steps)
      print(f"| {name} | {B} | {comp:.1f} | {phys:,.0f} | {c:,.0f} | {phys / c:.2f}x | {img:,.0f} |", flush=True)


if __name__ == "__main__":
  main()
