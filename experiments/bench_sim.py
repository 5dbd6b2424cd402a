"""Benchmark: simulation budgets per scene, MJX vs C MuJoCo in the same run.

For each scene: the compile time of one jitted (vmapped) control step, physics
steps/s at several batch sizes on the chosen backend(s), C MuJoCo
(``mujoco.rollout`` over the same batch, all host threads) as the baseline,
and rendered 64×64 images/s through ``Env.observe`` (every view of the scene,
with anchors and Jacobians).

    python experiments/bench_sim.py --backend mjx --batches 1,1024,16384   # GPU
    python experiments/bench_sim.py --backend c --batches 1,8,64           # CPU

``--compare-contacts``: the scenes' solver and contact settings against the
ones before issue 19 (``scenes.compose.CONTACTS`` vs ``LEGACY_CONTACTS``), both
models built in this process and timed in turns (holding home, objects resting
on the table): MJX contacts / constraint rows per environment, MJX physics
steps/s (a jitted, vmapped control step) and C ``mujoco.rollout`` steps/s::

    python experiments/bench_sim.py --compare-contacts --batches 1,8 --scenes panda,aloha  # CPU
    python experiments/bench_sim.py --compare-contacts --c-batches 0 --batches 1024,4096   # GPU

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
from ucag_jax.sim import envs, physics_c, physics_mjx, scenes
from ucag_jax.sim.scenes import compose
from ucag_jax.sim.view import HomeTask  # objects at home, never succeeds

from _timing import compile_seconds  # noqa: E402  (experiments/ is the script's directory)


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


# ---- --compare-contacts ------------------------------------------------------------------------


def _mjx_sizes(m: mujoco.MjModel) -> tuple[int, int]:
  """MJX's contacts and constraint rows per environment (static sizes of ``mjx.Data``)."""
  from mujoco import mjx
  d = mjx.make_data(mjx.put_model(m))
  return int(d._impl.contact.dist.shape[0]), int(d._impl.efc_J.shape[0])


def _mjx_stepper(m: mujoco.MjModel, B: int):
  """``(step, physics, compile_s)``: a jitted control step of B environments holding home."""
  sys = physics_mjx.load(m)
  qpos, ctrl = jnp.asarray(m.key_qpos[0]), jnp.asarray(m.key_ctrl[0])
  mpos, mquat = jnp.asarray(m.key_mpos[0].reshape(-1, 3)), jnp.asarray(m.key_mquat[0].reshape(-1, 4))
  one = physics_mjx.init(sys, qpos, ctrl, mpos, mquat)
  phys = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (B,) + x.shape), one)
  step = jax.jit(jax.vmap(lambda p: physics_mjx.step(sys, p, p.ctrl, p.mocap_pos, p.mocap_quat, envs.N_SUBSTEPS)))
  step, compile_s = compile_seconds(step, phys)
  phys = _block(step(_block(step(phys))))  # weak types settle after the first step
  return step, phys, compile_s


def _rate(fn, state, steps: int, B: int) -> tuple[float, object]:
  t0 = time.perf_counter()
  for _ in range(steps):
    state = fn(state)
  _block(state)
  return B * steps * envs.N_SUBSTEPS / (time.perf_counter() - t0), state


def compare_contacts(name: str, mjx_batches, c_batches, steps: int, reps: int) -> list[str]:
  """Markdown rows: before / after settings of one scene, MJX and C, timed in alternation (best of reps)."""
  configs = (("before", compose.LEGACY_CONTACTS), ("after", compose.CONTACTS))
  models = {k: compose.compile_model(name, c) for k, c in configs}
  sizes = {k: _mjx_sizes(m) for k, m in models.items()}
  rows = []
  for B in mjx_batches:
    steppers = {k: _mjx_stepper(m, B) for k, m in models.items()}
    best = {k: 0.0 for k in models}
    for _ in range(reps):
      for k, (fn, phys, _) in steppers.items():
        r, phys = _rate(fn, phys, steps, B)
        assert np.all(np.isfinite(np.asarray(phys.qpos))), f"NaN in the {k} MJX rollout"
        best[k] = max(best[k], r)
    for k in models:
      rows.append((name, "mjx", B, k, *sizes[k], steppers[k][2], best[k]))
  for B in c_batches:
    systems = {k: physics_c.load(m) for k, m in models.items()}
    init = {k: physics_c.init(s, np.tile(s.model.key_qpos[0], (B, 1)), np.tile(s.model.key_ctrl[0], (B, 1)),
                              np.tile(s.model.key_mpos[0].reshape(-1, 3), (B, 1, 1)) if s.model.nmocap else None,
                              np.tile(s.model.key_mquat[0].reshape(-1, 4), (B, 1, 1)) if s.model.nmocap else None)
            for k, s in systems.items()}
    best = {k: 0.0 for k in models}
    for _ in range(reps):
      for k, s in systems.items():
        m = s.model
        mp = np.tile(m.key_mpos[0].reshape(-1, 3), (B, 1, 1)) if m.nmocap else None
        mq = np.tile(m.key_mquat[0].reshape(-1, 4), (B, 1, 1)) if m.nmocap else None
        ctrl = np.tile(m.key_ctrl[0], (B, 1))
        fn = lambda p, s=s, ctrl=ctrl, mp=mp, mq=mq: physics_c.step(s, p, ctrl, mp, mq, envs.N_SUBSTEPS)
        r, init[k] = _rate(fn, init[k], steps, B)
        best[k] = max(best[k], r)
    for k in models:
      rows.append((name, "c", B, k, *sizes[k], float("nan"), best[k]))
  out = []
  for i in range(0, len(rows), 2):
    (n, eng, B, _, nc0, ne0, comp0, r0), (_, _, _, _, nc1, ne1, comp1, r1) = rows[i], rows[i + 1]
    comp = "" if eng == "c" else f"{comp0:.1f} / {comp1:.1f}"
    out.append(f"| {n} | {eng} | {B} | {nc0} / {nc1} | {ne0} / {ne1} | {comp} | {r0:,.0f} | {r1:,.0f} | "
               f"{r1 / r0:.2f}x |")
  return out


def _settings_line(c: compose.ContactSettings) -> str:
  pad = "the robot MJCF's" if c.pad_condim is None else c.pad_condim
  return (f"iterations {c.iterations}, ls_iterations {c.ls_iterations}, pad condim {pad}, floor contacts "
          f"{'on' if c.floor_collides else 'off'}, max_contact_points {c.max_contact_points}, max_geom_pairs "
          f"{c.max_geom_pairs}")


def main_compare(args):
  dev = jax.devices()[0]
  print(f"# bench_sim --compare-contacts  device={dev.device_kind} ({dev.platform})  jax={jax.__version__}  "
        f"mujoco={mujoco.__version__}  host threads={physics_c.available_cpus()}  {envs.N_SUBSTEPS} substeps of "
        f"{scenes.TIMESTEP} s per control step, {args.steps} timed control steps, best of {args.reps} in turns\n")
  print(f"- before: {_settings_line(compose.LEGACY_CONTACTS)}")
  print(f"- after: {_settings_line(compose.CONTACTS)}\n")
  print("| scene | engine | B | MJX contacts before / after | MJX rows before / after | compile s before / after "
        "| physics steps/s before | after | after / before |")
  print("|---|---|---:|---|---|---|---:|---:|---:|")
  ints = lambda s: [int(b) for b in s.split(",") if b and int(b) > 0]
  for name in args.scenes.split(","):
    for row in compare_contacts(name, ints(args.batches), ints(args.c_batches), args.steps, args.reps):
      print(row, flush=True)


def main():
  ap = argparse.ArgumentParser()
  ap.add_argument("--backend", default=None, help="mjx | c (default: from the JAX device)")
  ap.add_argument("--scenes", default="panda,aloha,gr1,human_hand")
  ap.add_argument("--batches", default="1,8,64")
  ap.add_argument("--steps", type=int, default=5, help="timed control steps per batch size")
  ap.add_argument("--render-max", type=int, default=4096, help="largest batch that is rendered")
  ap.add_argument("--compare-contacts", action="store_true",
                  help="time the scenes' contact settings against those before issue 19 (MJX and C)")
  ap.add_argument("--c-batches", default="1,8", help="--compare-contacts: C rollout batch sizes (0: none)")
  ap.add_argument("--reps", type=int, default=3, help="--compare-contacts: timed turns per setting (best kept)")
  args = ap.parse_args()
  if args.compare_contacts:
    return main_compare(args)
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
