"""pick_cube in distribution and under chosen perturbation families, for several checkpoints, on the
same seeds (the suites' own items), one batch per checkpoint on the C backend.

  python experiments/perturb_pick.py CKPT [CKPT ...] [--families background,noise] [--episodes 50]
      [--task pick_cube] [--json OUT]

Prints one row per checkpoint: successes per item, and, for the first two checkpoints, the paired
per-episode counts (only A / only B) and the exact McNemar p-value on each item. The items are those
of ``single_arm`` and ``perturb`` (severity as in the suite), so the counts equal
``python -m ucag_jax.eval --suite single_arm,perturb --full --tasks TASK`` on those items.
"""

import argparse
import json
import math

import numpy as np

from ucag_jax.eval import batch as batch_lib
from ucag_jax.eval import policies, suites
from ucag_jax.train import checkpoint as ckpt_lib


def mcnemar_p(b: int, c: int) -> float:
  """Exact two-sided McNemar p for b and c discordant pairs."""
  n = b + c
  if n == 0:
    return 1.0
  k = min(b, c)
  return min(1.0, 2 * sum(math.comb(n, i) for i in range(k + 1)) / 2**n)


def main():
  ap = argparse.ArgumentParser()
  ap.add_argument("ckpts", nargs="+")
  ap.add_argument("--families", default="background")
  ap.add_argument("--episodes", type=int, default=50)
  ap.add_argument("--task", default="pick_cube")
  ap.add_argument("--json", default=None)
  a = ap.parse_args()
  fams = [f for f in a.families.split(",") if f]
  items = [i for i in suites.get_suite("single_arm").items if i.task == a.task]
  items += [i for i in suites.get_suite("perturb").items
            if i.task == a.task and i.perturbation is not None and i.perturbation.family in fams]
  names = ["none"] + [i.perturbation.family for i in items[1:]]
  env = batch_lib.suite_env("panda", backend="c")
  per = {}
  print(f"panda/{a.task}, {a.episodes} episodes an item, C backend; items: {', '.join(names)}")
  print("| checkpoint | " + " | ".join(names) + " |\n|---|" + "---:|" * len(names))
  for path in a.ckpts:
    params, cfg, p = policies.load_checkpoint(path)
    rec = (ckpt_lib.read_meta(p).get("config") or {}).get("eval_mode", {})
    mode = rec.get("mode", "learned") if isinstance(rec, dict) else "learned"
    pol = policies.LearnedPolicy(params, cfg, mode)
    res = batch_lib.evaluate_suite(env, pol, items, a.episodes)
    per[path] = [np.asarray(r.success, bool) for r in res]
    print(f"| {path} | " + " | ".join(f"{int(s.sum())} / {a.episodes}" for s in per[path]) + " |", flush=True)
  if len(a.ckpts) >= 2:
    A, B = per[a.ckpts[0]], per[a.ckpts[1]]
    for n, x, y in zip(names, A, B):
      b, c = int((x & ~y).sum()), int((~x & y).sum())
      print(f"{n}: only first {b}, only second {c}, McNemar exact p = {mcnemar_p(b, c):.3g}")
  if a.json:
    with open(a.json, "w") as f:
      json.dump({k: [v.tolist() for v in vs] for k, vs in per.items()} | {"items": names}, f)


if __name__ == "__main__":
  main()
