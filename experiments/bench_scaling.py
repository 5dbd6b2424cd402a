"""Benchmark: data-parallel training and sharded closed-loop evaluation, 1 device against N.

Training: the library's jitted ``train_step`` over a ``Mesh`` of the first n
devices at a fixed per-device batch (global batch n x b), on batches of the
real shapes (random contents), each stage; samples/s and the scaling
efficiency ``(samples/s on n) / (n x samples/s on 1)``. Equivalence: the
losses of ``--check-steps`` steps at one global batch on 1 device and on n
devices (they must agree to float tolerance).

Evaluation: one suite (default ``single_arm``), ``--episodes`` per item, the
environments split over the devices (``rollout.evaluate(devices=...)``);
episodes/hour on 1 device and on all, and whether the success counts are
identical (they must be: the same seeds, a deterministic policy).

    python experiments/bench_scaling.py                                  # whatever devices exist
    XLA_FLAGS=--xla_force_host_platform_device_count=4 JAX_PLATFORMS=cpu \\
      python experiments/bench_scaling.py --config tiny --per-device-batch 4 --episodes 4   # a CPU rehearsal
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

from ucag_jax.data.synthetic import random_batch
from ucag_jax.policy import config as pconfig
from ucag_jax.policy import model as model_lib
from ucag_jax.train import loop, losses, optim, sharding


def _fit_steps(cfg, stage: int, devices, global_batch: int, steps: int, timed: int):
  """Losses of ``steps`` steps (batch i = random_batch(seed=i)) and samples/s over ``timed`` more."""
  params = model_lib.init_policy(jax.random.PRNGKey(0), cfg)
  groups = losses.trained_groups(stage, params)
  tx = optim.OptimConfig(lr_backbone=1e-4, lr_action=1e-4, warmup_steps=2, total_steps=1000).create(params, groups)
  mesh = sharding.make_mesh(devices)

  def loss_fn(p, batch, key):
    return losses.stage_loss(p, batch, cfg, stage, key=key)

  step = loop.make_train_step(loss_fn, tx, trainable=optim.trainable_mask(params, groups), mesh=mesh)
  state = sharding.replicate(loop.init_state(params, tx, jax.random.PRNGKey(1)), mesh)
  batches = [sharding.shard_batch(random_batch(global_batch, cfg, seed=i), mesh) for i in range(max(steps, 2))]
  out = []
  for i in range(steps):
    state, m = step(state, batches[i])
    out.append(float(m["loss"]))
  t0 = time.perf_counter()
  for i in range(timed):
    state, m = step(state, batches[i % len(batches)])
  jax.block_until_ready(m["loss"])
  dt = (time.perf_counter() - t0) / max(timed, 1)
  return out, global_batch / dt


def bench_training(args, n_all: int) -> None:
  cfg = pconfig.get_config(args.config)
  devs = jax.devices()
  print(f"\n## Training ({args.config}, per-device batch {args.per_device_batch}, {args.steps} timed steps)\n")
  print("| stage | devices | global batch | samples/s | per device | efficiency | loss 1 dev vs n dev "
        f"({args.check_steps} steps, global batch {args.per_device_batch * n_all}) |")
  print("|---|---|---|---|---|---|---|")
  for stage in [int(s) for s in args.stages.split(",") if s]:
    _, one = _fit_steps(cfg, stage, devs[:1], args.per_device_batch, 1, args.steps)
    ref, _ = _fit_steps(cfg, stage, devs[:1], args.per_device_batch * n_all, args.check_steps, 0)
    for n in sorted({1, n_all}):
      if n == 1:
        print(f"| {stage} | 1 | {args.per_device_batch} | {one:.1f} | {one:.1f} | 1.00 | – |", flush=True)
        continue
      _, sps = _fit_steps(cfg, stage, devs[:n], args.per_device_batch * n, 1, args.steps)
      got, _ = _fit_steps(cfg, stage, devs[:n], args.per_device_batch * n, args.check_steps, 0)
      diff = max(abs(a - b) / max(abs(a), 1e-12) for a, b in zip(ref, got))
      print(f"| {stage} | {n} | {args.per_device_batch * n} | {sps:.1f} | {sps / n:.1f} | "
            f"{sps / (n * one):.2f} | max rel. diff {diff:.1e} ({'equal' if diff < 1e-4 else 'DIFFERENT'}) |",
            flush=True)


def bench_eval(args, n_all: int) -> None:
  from ucag_jax.eval import policies, rollout, suites  # noqa: PLC0415
  from ucag_jax.sim import envs, tasks  # noqa: PLC0415
  if args.ckpt:
    params, cfg, _ = policies.load_checkpoint(args.ckpt)
  else:
    cfg = pconfig.get_config(args.config)
    params = model_lib.init_policy(jax.random.PRNGKey(0), cfg)
  learned = policies.LearnedPolicy(params, cfg, "learned", k=5)
  oracles = {}

  def policy_for(env):  # --mode oracle: the scripted experts, so that the successes are not all zero
    if args.mode == "learned":
      return learned
    return oracles.setdefault(id(env), policies.OraclePolicy(env))
  suite = suites.get_suite(args.suite)
  backend = args.backend or envs.default_backend()
  print(f"\n## Closed-loop evaluation ({args.suite}: {len(suite.items)} items x {args.episodes} episodes, "
        f"backend {backend}, " + ("scripted experts" if args.mode == "oracle" else
                                 'checkpoint ' + args.ckpt if args.ckpt else 'fresh ' + args.config + ' policy')
        + ")\n")
  print("| devices | wall s (after compile) | episodes/hour | successes per item |")
  print("|---|---|---|---|")
  env_cache, results = {}, {}
  for n in sorted({1, n_all}):
    devices = jax.devices()[:n]
    for timed in (False, True):  # the first pass compiles
      t0, succ = time.perf_counter(), []
      for item in suite.items:
        key = (item.embodiment, item.task)
        if key not in env_cache:
          env_cache[key] = envs.Env(item.embodiment, tasks.get_task(item.task), backend=backend,
                                    image_size=cfg.image_size)
        r = rollout.evaluate(env_cache[key], policy_for(env_cache[key]), item.seeds(args.episodes),
                             perturbation=item.perturbation,
                             max_steps=args.max_steps, devices=devices)
        succ.append(int(r.success.sum()))
      dt = time.perf_counter() - t0
    results[n] = succ
    eps = len(suite.items) * args.episodes
    print(f"| {n} | {dt:.1f} | {3600 * eps / dt:.0f} | {succ} |", flush=True)
  if n_all > 1:
    same = results[1] == results[n_all]
    print(f"\nsuccess counts on 1 and {n_all} devices: {'identical' if same else 'DIFFERENT'}")


def main():
  ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  ap.add_argument("--config", default="base")
  ap.add_argument("--stages", default="1,2,3")
  ap.add_argument("--per-device-batch", type=int, default=64)
  ap.add_argument("--steps", type=int, default=10, help="timed training steps")
  ap.add_argument("--check-steps", type=int, default=3, help="steps whose losses are compared")
  ap.add_argument("--suite", default="single_arm")
  ap.add_argument("--episodes", type=int, default=16, help="per item (divisible by the device count)")
  ap.add_argument("--max-steps", type=int, default=None, help="control steps (default: the task's limit)")
  ap.add_argument("--backend", default=None, choices=("c", "mjx"))
  ap.add_argument("--ckpt", default=None, help="evaluate this checkpoint (default: a fresh policy)")
  ap.add_argument("--mode", default="learned", choices=("learned", "oracle"), help="the evaluated policy")
  ap.add_argument("--skip", default="", help="train | eval")
  args = ap.parse_args()
  n = jax.device_count()
  kinds = sorted({d.device_kind for d in jax.devices()})
  print(f"# bench_scaling: {n} x {', '.join(kinds)} ({jax.devices()[0].platform}), jax {jax.__version__}")
  if n == 1:
    print("(one device: only the baseline rows; force host devices or use a multi-GPU machine to scale)")
  if "train" not in args.skip:
    bench_training(args, n)
  if "eval" not in args.skip:
    if args.episodes % n:
      raise SystemExit(f"--episodes {args.episodes} is not divisible by the {n} devices")
    bench_eval(args, n)


if __name__ == "__main__":
  main()
