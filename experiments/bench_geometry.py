"""Benchmark: FK + site Jacobians and translate(), JAX vs MuJoCo C, one table.

For each embodiment (and for all of them stacked, vmapped in one call) this
measures anchor-site FK + Jacobian evaluations per second at batch sizes
1 … 65,536 on the default JAX device, beside MuJoCo C in the same process
(``mj_kinematics`` + ``mj_jacSite`` for every anchor site, in a Python loop
over samples: the natural single-threaded baseline), and the ratio. Then
``translate``: the latency of one jitted call (H = 30, gr1) before issue 17
(``_translate_before``, the old implementation kept here verbatim) and after,
interleaved in one process so both see the same load (best and median of
many 20-call windows: on a shared CPU the best window approaches the unloaded
latency), and batched calls per second.

    python experiments/bench_geometry.py [--max-batch 65536] [--only translate] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

import ucag_jax
from ucag_jax import anchors as A
from ucag_jax import geometry as G
from ucag_jax import embodiments
from ucag_jax import kinematics as K
from ucag_jax import layout
from ucag_jax import translation as TR

ROBOTS = ["panda", "aloha", "arx", "gr1", "human_hand"]


# ---- the baseline: translate before issue 17, verbatim but for names ---------------------------------------
def _split_state_before(state, state_mask, J, robot):
  if isinstance(state, (tuple, list)):
    if len(state) != 2:
      raise ValueError("state must be an (80,) array or a (values (80,), mask (80,)) pair")
    state, state_mask = state
  state = jnp.asarray(state)
  if state.shape != (layout.COMMAND_DIM,):
    raise ValueError(f"state must have shape (80,) in the command layout, got {tuple(state.shape)}")
  if state_mask is None:
    if robot is not None:
      state_mask = robot.command_mask
    else:
      # Without a mask, the slots that move an anchor are the active ones.
      state_mask = jnp.any(J != 0, axis=(0, 1))
  state_mask = jnp.asarray(state_mask, bool)
  if state_mask.shape != (layout.COMMAND_DIM,):
    raise ValueError(f"state mask must have shape (80,), got {tuple(state_mask.shape)}")
  return state, state_mask


def _translate_before(g: jax.Array, state, T: jax.Array, J: jax.Array, *,
                      state_mask: jax.Array | None = None,
                      motion_mask: jax.Array | None = None,
                      robot: A.RobotGeometry | None = None,
                      hand_open: jax.Array | None = None,
                      hand_closed: jax.Array | None = None,
                      clamp_to_limits: bool = True,
                      damping_m: float = TR.DEFAULT_DAMPING_M,
                      rot_weight_m: float = TR.DEFAULT_ROT_WEIGHT_M) -> tuple[jax.Array, jax.Array]:
  """``translate`` as it was before issue 17 (per-step vmap of a 14×14 Cholesky), kept as the baseline."""
  g = jnp.asarray(g)
  if g.ndim != 2 or g.shape[-1] != layout.MOTION_DIM:
    raise ValueError(f"g must have shape (H, 30), got {tuple(g.shape)}; vmap for batches")
  if tuple(T.shape) != (4, 4):
    raise ValueError(f"T (T_base_cam) must have shape (4, 4), got {tuple(T.shape)}")
  if tuple(J.shape) != TR.JACOBIAN_SHAPE:
    raise ValueError(f"J must have shape {TR.JACOBIAN_SHAPE} (arm, [p0 xyz, p1 xyz, ang xyz], slot), "
                     f"got {tuple(J.shape)}")
  state, smask = _split_state_before(state, state_mask, J, robot)
  H = g.shape[0]
  mmask = jnp.ones((H, layout.MOTION_DIM), bool) if motion_mask is None else jnp.asarray(motion_mask, bool)
  if mmask.shape != g.shape:
    raise ValueError(f"motion_mask must have shape {tuple(g.shape)}, got {tuple(mmask.shape)}")
  dtype = jnp.result_type(g.dtype, T.dtype, J.dtype, state.dtype)

  hand_slot = jnp.zeros((2, layout.COMMAND_DIM), bool)
  hand_slot = hand_slot.at[0, layout.CMD_BLOCKS["left_hand"]].set(True)
  hand_slot = hand_slot.at[1, layout.CMD_BLOCKS["right_hand"]].set(True)
  hand_slot = hand_slot & smask[None]
  if robot is not None:
    hand_open = robot.hand_open if hand_open is None else hand_open
    hand_closed = robot.hand_closed if hand_closed is None else hand_closed
  if hand_open is None:
    hand_open = jnp.ones(layout.COMMAND_DIM, dtype)
  if hand_closed is None:
    hand_closed = jnp.zeros(layout.COMMAND_DIM, dtype)
  joint_cols = smask & ~jnp.any(hand_slot, axis=0)  # arm + waist (+ base) slots

  R_bc = T[:3, :3].astype(dtype)
  axis_b = R_bc[:, 2]  # the camera's optical axis in the base frame
  Jc = J.astype(dtype) * joint_cols.astype(dtype)  # (2, 9, 80)
  A_rows = jnp.concatenate([
      jnp.concatenate([Jc[m, 0:3], Jc[m, 3:6], rot_weight_m * (axis_b @ Jc[m, 6:9])[None]], axis=0)
      for m in range(2)], axis=0)  # (14, 80)

  def one_step(g_h, m_h):
    rows_x, rows_w = [], []
    for m, side in enumerate(("left", "right")):
      b = layout.MOTION_BLOCKS[side].start
      dp0 = R_bc @ g_h[b:b + 3]
      dp1 = R_bc @ g_h[b + 3:b + 6]
      dpsi = G.safe_atan2(g_h[b + 6], g_h[b + 7])
      rows_x += [dp0, dp1, (rot_weight_m * dpsi)[None]]
      rows_w += [m_h[b:b + 3], m_h[b + 3:b + 6], (m_h[b + 6] & m_h[b + 7])[None]]
    x = jnp.concatenate(rows_x)
    w = jnp.concatenate(rows_w).astype(dtype)
    # Rows are in base coordinates now, but a mask entry belongs to a camera
    # axis: a row is kept when all three camera channels of its anchor are.
    w = w.reshape(-1)
    w3 = jnp.concatenate([jnp.repeat(jnp.min(w[0:3]), 3), jnp.repeat(jnp.min(w[3:6]), 3), w[6:7],
                          jnp.repeat(jnp.min(w[7:10]), 3), jnp.repeat(jnp.min(w[10:13]), 3), w[13:14]])
    A = A_rows * w3[:, None]
    M = A @ A.T + (damping_m ** 2) * jnp.eye(A.shape[0], dtype=dtype)
    y = jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(M), w3 * x)
    du = A.T @ y  # (80,)
    gam = jnp.stack([g_h[layout.MOTION_BLOCKS[s].start + 8] for s in ("left", "right")])
    gam_ok = jnp.stack([m_h[layout.MOTION_BLOCKS[s].start + 8] for s in ("left", "right")])
    gam = jnp.clip(gam, 0.0, 1.0)
    hand_cmd = hand_closed + jnp.einsum("m,mk->k", gam, hand_slot.astype(dtype)) * (hand_open - hand_closed)
    use_hand = jnp.any(hand_slot & gam_ok[:, None], axis=0)
    u = jnp.where(use_hand, hand_cmd, state + du)
    step_any = jnp.any(m_h)
    u = jnp.where(step_any, u, state)
    return u

  u = jax.vmap(one_step)(g, mmask)
  if robot is not None and clamp_to_limits:
    u = jnp.clip(u, robot.q_lo, robot.q_hi)
  mask = jnp.broadcast_to(smask, u.shape)
  return jnp.where(mask, u, 0.0).astype(dtype), mask



def _time(fn, *args, min_time=0.3, max_reps=200):
  out = fn(*args)
  jax.block_until_ready(out)  # compile + warm up
  out = fn(*args)
  jax.block_until_ready(out)
  reps, t0 = 0, time.perf_counter()
  while True:
    jax.block_until_ready(fn(*args))
    reps += 1
    dt = time.perf_counter() - t0
    if dt > min_time or reps >= max_reps:
      return dt / reps


def _c_rate(name, n=2000):
  emb = embodiments.get(name)
  m = emb.model()
  d = mujoco.MjData(m)
  sites = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s) for s in A.anchor_site_names(emb)]
  jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
  rng = np.random.default_rng(0)
  qs = rng.uniform(-1, 1, (n, m.nq))
  t0 = time.perf_counter()
  for i in range(n):
    d.qpos[:] = qs[i]
    mujoco.mj_kinematics(m, d)
    for s in sites:
      mujoco.mj_jacSite(m, d, jp, jr, s)
  return n / (time.perf_counter() - t0)


def _bench_fk(batches, geoms):
  rows = []
  c_rates = {n: _c_rate(n) for n in ROBOTS}
  print("\n## FK + Jacobian of all anchor sites (evaluations/s)\n")
  print("| embodiment | J | sites | " + " | ".join(f"B={b}" for b in batches) + " | MuJoCo C | best ratio |")
  print("|---|---|---|" + "---|" * len(batches) + "---|---|")
  for n in ROBOTS:
    chain = geoms[n].chain  # numpy, closed over: static topology (the usual use)
    f = jax.jit(jax.vmap(lambda q, c=chain: K.fk_and_jacobian(c, q)))
    rates = []
    for b in batches:
      q = jax.random.uniform(jax.random.PRNGKey(b), (b, chain.nq), minval=-1.0, maxval=1.0)
      rates.append(b / _time(f, q))
    best = max(rates)
    rows.append({"embodiment": n, "rates": dict(zip(batches, rates)), "c_rate": c_rates[n]})
    print(f"| {n} | {chain.nq} | {chain.num_sites} | " + " | ".join(f"{r:,.0f}" for r in rates)
          + f" | {c_rates[n]:,.0f} | {best / c_rates[n]:,.1f}x |")

  # All five stacked: one vmapped call over (embodiment, batch); the chains
  # are data here (traced), so the tree walk is a fori_loop.
  stacked = jax.tree_util.tree_map(jnp.asarray, A.stack_geometries([geoms[n] for n in ROBOTS]).chain)
  E, nq = len(ROBOTS), stacked.q_valid.shape[-1]
  fk_st = jax.jit(jax.vmap(jax.vmap(K.fk_and_jacobian, in_axes=(None, 0)), in_axes=(0, 0)))
  rates = []
  for b in batches:
    per = max(1, b // E)
    q = jax.random.uniform(jax.random.PRNGKey(b), (E, per, nq), minval=-1.0, maxval=1.0)
    rates.append(E * per / _time(fk_st, stacked, q))
  c_mix = len(ROBOTS) / sum(1.0 / c_rates[n] for n in ROBOTS)
  rows.append({"embodiment": "stacked", "rates": dict(zip(batches, rates)), "c_rate": c_mix})
  print(f"| all 5 stacked | {nq} (pad) | {stacked.num_sites} | " + " | ".join(f"{r:,.0f}" for r in rates)
        + f" | {c_mix:,.0f} | {max(rates) / c_mix:,.1f}x |")

  return rows


def main():
  ap = argparse.ArgumentParser()
  ap.add_argument("--max-batch", type=int, default=65536)
  ap.add_argument("--only", choices=("all", "translate"), default="all",
                  help="'translate': only the translate tables (before/after and batched)")
  ap.add_argument("--single-reps", type=int, default=5, help="interleaved before/after rounds per single-call case")
  ap.add_argument("--json", default=None)
  args = ap.parse_args()
  dev = jax.devices()[0]
  print(f"# bench_geometry  device={dev.device_kind} ({dev.platform})  jax={jax.__version__}  "
        f"mujoco={mujoco.__version__}  host={platform.processor() or platform.machine()}  dtype=float32")
  batches = [b for b in (1, 16, 256, 4096, 65536, 1048576) if b <= args.max_batch]
  geoms = {n: A.robot_geometry(n) for n in ROBOTS}
  if args.only != "translate":
    fk_rows = _bench_fk(batches, geoms)
  else:
    fk_rows = []
  trows = _bench_translate(batches, geoms, args.single_reps)
  if args.json:
    with open(args.json, "w") as f:
      json.dump({"device": dev.device_kind, "fk": fk_rows, "translate": trows}, f, indent=1)


def _time_windows(fn, *args, calls=20, windows=100):
  """Seconds per call in each of ``windows`` short windows of ``calls`` calls (sorted).

  Short windows (about a millisecond) let some of them run between the time
  slices of other jobs on a shared CPU, so the best window approaches the
  unloaded latency and the median shows the loaded one.
  """
  jax.block_until_ready(fn(*args))
  jax.block_until_ready(fn(*args))
  out = []
  for _ in range(windows):
    t0 = time.perf_counter()
    for _ in range(calls):
      jax.block_until_ready(fn(*args))
    out.append((time.perf_counter() - t0) / calls)
  return sorted(out)


def _bench_translate(batches, geoms, reps):
  """translate before (``_translate_before``) and after, same inputs, same process, interleaved."""
  print("\n## translate(g, state, T, J), H = 30, gr1 (one robot)\n")
  geom = geoms["gr1"]
  state = jnp.zeros(80, jnp.float32)
  J = TR.anchor_jacobian(geom.chain, A.chain_q(geom, state), geom).astype(jnp.float32)
  T = jnp.eye(4, dtype=jnp.float32)
  impls = {"before": _translate_before, "after": ucag_jax.translate}
  g1 = jnp.full((30, 30), 0.01, jnp.float32)
  m_end = jnp.ones((30, 30), bool).at[20:].set(False)  # a window past the episode's end at step 20
  m_steps = m_end.at[5, 3].set(False)  # and one channel dropped at step 5: rows differ between steps
  cases = [("single call, no motion_mask", lambda f: jax.jit(lambda g, s, T_, J_: f(g, s, T_, J_, robot=geom)),
            (g1, state, T, J)),
           ("single call, motion_mask (steps 20-29 past the end)",
            lambda f: jax.jit(lambda g, s, T_, J_, m: f(g, s, T_, J_, robot=geom, motion_mask=m)),
            (g1, state, T, J, m_end)),
           ("single call, motion_mask (past the end + a channel dropped at step 5)",
            lambda f: jax.jit(lambda g, s, T_, J_, m: f(g, s, T_, J_, robot=geom, motion_mask=m)),
            (g1, state, T, J, m_steps))]
  print("| call | before µs (best window) | after µs (best window) | before µs (median) | after µs (median) "
        "| speed-up (best) |")
  print("|---|---|---|---|---|---|")
  out = {}
  fns = [{k: make(f) for k, f in impls.items()} for _, make, _ in cases]
  times = [{k: [] for k in impls} for _ in cases]
  for (_, _, args), fn in zip(cases, fns):  # compile and warm everything before any timing
    for f in fn.values():
      _time_windows(f, *args, windows=5)
  for _ in range(reps):  # interleaved rounds (cases, then before/after), so all see the same load
    for (name, _, args), fn, tm in zip(cases, fns, times):
      for k, f in fn.items():
        tm[k] += _time_windows(f, *args)
  for (name, _, _), tm in zip(cases, times):
    best = {k: min(v) for k, v in tm.items()}
    med = {k: float(np.median(v)) for k, v in tm.items()}
    out[name] = {"before_best_us": best["before"] * 1e6, "after_best_us": best["after"] * 1e6,
                 "before_median_us": med["before"] * 1e6, "after_median_us": med["after"] * 1e6}
    print(f"| {name} | {best['before'] * 1e6:,.0f} | {best['after'] * 1e6:,.0f} | {med['before'] * 1e6:,.0f} "
          f"| {med['after'] * 1e6:,.0f} | {best['before'] / best['after']:.2f}x |")

  print("\n## translate(g, state, T, J), H = 30, vmapped over a batch (calls/s in the best window)\n")
  print("| batch | before calls/s | after calls/s |")
  print("|---|---|---|")
  print(f"| 1 (unbatched, best window) | {1e6 / out[cases[0][0]]['before_best_us']:,.0f} "
        f"| {1e6 / out[cases[0][0]]['after_best_us']:,.0f} |")
  for b in [b for b in batches if 1 < b <= 65536]:
    g = jnp.full((b, 30, 30), 0.01, jnp.float32)
    trs = {k: jax.jit(jax.vmap(lambda g_, s, T_, J_, f=f: f(g_, s, T_, J_, robot=geom), in_axes=(0, None, None, None)))
           for k, f in impls.items()}
    rate = {k: 0.0 for k in impls}
    for _ in range(reps):  # interleaved; best window, as for the single calls
      for k, tr in trs.items():
        rate[k] = max(rate[k], b / _time_windows(tr, g, state, T, J, calls=max(1, 256 // b), windows=10)[0])
    out[str(b)] = rate
    print(f"| {b} | {rate['before']:,.0f} | {rate['after']:,.0f} |")
  return out


if __name__ == "__main__":
  main()
