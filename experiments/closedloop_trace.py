"""Where a checkpoint's closed loop goes, next to the scripted expert's, from the same starts.

  python experiments/closedloop_trace.py [CKPT] [--embodiment panda] [--task pick_cube]
      [--seeds train|eval] [--episodes 2] [--steps 70] [--every 10]

Both policies run through the evaluation harness's own pieces (``rollout.start``,
``rollout.observe_one``, the policy's ``act``, ``Env.step_batch``) on the C
backend. Every ``--every`` control steps it prints, per episode, the learned
and the expert grasp point p1 (manipulator 0, world frame, m), their distance,
and the first hand slot's proprioception (for the panda the finger opening, m).
``--seeds train`` takes the seeds of the generator's first shards of that task
(layouts the demonstrations covered, if the store was made with the same
``--per-shard``, default 5); ``--seeds eval`` the task's in-distribution suite
seeds. A policy that tracks the expert on training layouts but not on others
does not generalise; one that drifts on both has not fitted the motion.
"""

import argparse

import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax import experts
from ucag_jax import layout
from ucag_jax.data import generate
from ucag_jax.eval import policies, rollout, suites
from ucag_jax.sim import envs, tasks


def trace(env, pol, seeds, steps: int, every: int):
  """``[(t, p1 (B, 3), hand (B,))]`` every ``every`` control steps of ``pol`` from ``seeds``."""
  state, setup, _ = rollout.start(env, seeds)
  post = rollout.post_spec(env, None)
  obs_fn = jax.jit(jax.vmap(lambda s, *a: rollout.observe_one(env, s, post, *a)))
  observe = lambda st: obs_fn(setup, *(np.asarray(x) for x in ((st.qpos,) + tuple(env.poses(st)))))
  hand_slots = layout.command_block_mask(("left_hand", "right_hand"))
  hand = int(np.flatnonzero(np.asarray(env.robot.command_mask) & hand_slots)[0])
  obs = observe(state)
  ctx = pol.init(env, state, obs, setup)
  act = jax.jit(pol.act)
  out = []
  for i in range(steps // pol.k):
    t = i * pol.k
    obs = observe(state)
    if t % every == 0:
      out.append((t, np.asarray(obs.p1_world)[:, 0].copy(), np.asarray(obs.proprio)[:, hand].copy()))
    chunk, mask = act(ctx, obs, jnp.asarray(t, jnp.int32), experts.targets_80(env, jnp.asarray(state.ctrl)))
    chunk, mask = np.asarray(chunk, np.float64), np.asarray(mask)
    for j in range(pol.k):
      state = env.step_batch(state, chunk[:, j], mask)
  return out, np.asarray(state.ever_success, bool)


def main():
  ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  ap.add_argument("ckpt", nargs="?", default="assets/checkpoints/reference.npz")
  ap.add_argument("--embodiment", default="panda")
  ap.add_argument("--task", default="pick_cube")
  ap.add_argument("--seeds", choices=("train", "eval"), default="train")
  ap.add_argument("--per-shard", type=int, default=5, help="the store's episodes per shard (--seeds train)")
  ap.add_argument("--episodes", type=int, default=2)
  ap.add_argument("--steps", type=int, default=70)
  ap.add_argument("--every", type=int, default=10, help="a multiple of 5 (the learned policy's k)")
  a = ap.parse_args()
  params, cfg, path = policies.load_checkpoint(a.ckpt)
  env = envs.Env(a.embodiment, tasks.get_task(a.task), backend="c", image_size=cfg.image_size)
  if a.seeds == "train":
    seeds = [generate.Job(a.embodiment, a.task, "", p, a.per_shard).seed(0) for p in range(a.episodes)]
  else:
    item = next(i for s in suites.SUITES.values() for i in s.items
                if i.embodiment == a.embodiment and i.task == a.task and i.perturbation is None)
    seeds = list(item.seeds(a.episodes))
  learned, ok_l = trace(env, policies.LearnedPolicy(params, cfg, "learned", k=5), seeds, a.steps, a.every)
  expert, ok_e = trace(env, policies.OraclePolicy(env), seeds, a.steps, a.every)
  print(f"checkpoint {path}; {a.embodiment}/{a.task}, {a.seeds} seeds {seeds}; p1 world (m), hand slot\n")
  print("| t | episode | learned p1 | expert p1 | distance | learned hand | expert hand |")
  print("|---:|---:|---|---|---:|---:|---:|")
  for (t, pl, hl), (_, pe, he) in zip(learned, expert):
    for b in range(len(seeds)):
      fmt = lambda p: "(" + ", ".join(f"{v:+.3f}" for v in p[b]) + ")"
      print(f"| {t} | {b} | {fmt(pl)} | {fmt(pe)} | {np.linalg.norm(pl[b] - pe[b]):.3f} | {hl[b]:.3f} | {he[b]:.3f} |")
  print(f"\nsuccess within {a.steps} steps: learned {ok_l.tolist()}, expert {ok_e.tolist()}")


if __name__ == "__main__":
  main()
