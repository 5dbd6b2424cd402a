"""Success rate of the scripted experts (C MuJoCo backend), one row per embodiment and task.

    python experiments/expert_success.py --embodiments panda,human_hand --seeds 200
    python experiments/expert_success.py --embodiments panda --seeds 40 --start-noise 0.3

``--start-noise RAD`` starts every episode from a random arm pose near home
(``experts.run``'s ``start_noise_rad``), ``--action-noise RAD`` perturbs the
executed arm targets (``action_noise_rad``).

Seeds 0 .. N-1 (``experts.seed_keys``), rolled in batches; images are rendered
at a small side (the experts read only geometry from the observations). Prints
a markdown table (embodiment, task, episodes, successes, rate, mean control
steps of the successful episodes) and optionally writes it to ``--out``.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import platform
import sys
import time

os.environ.setdefault("JAX_PLATFORMS", "cpu")
if "--xla_cpu_use_fusion_emitters" not in os.environ.get("XLA_FLAGS", ""):
  os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_use_fusion_emitters=false").strip()

import numpy as np  # noqa: E402

from ucag_jax.data import experts  # noqa: E402
from ucag_jax.sim import envs  # noqa: E402
from ucag_jax.sim import tasks  # noqa: E402


def rate(embodiment: str, task_name: str, seeds: np.ndarray, batch: int, image_size: int,
         backend: str = "c", start_noise_rad: float = 0.0, action_noise_rad: float = 0.0) -> dict:
  """Roll the expert on every seed; returns counts, rate, mean steps and the failed seeds."""
  env = envs.Env(embodiment, tasks.get_task(task_name), backend=backend, image_size=image_size)
  expert = experts.Expert(env)
  ok, steps, choice = [], [], []
  t0 = time.time()
  for i in range(0, len(seeds), batch):
    s = seeds[i:i + batch]
    res = experts.run(env, experts.seed_keys(s), record=False, seeds=s, expert=expert,
                      start_noise_rad=start_noise_rad, action_noise_rad=action_noise_rad)
    ok.append(res.success)
    steps.append(res.n_steps)
    choice.append(np.asarray(res.params.choice))
  ok, steps, choice = np.concatenate(ok), np.concatenate(steps), np.concatenate(choice)
  return dict(embodiment=embodiment, task=task_name, episodes=len(seeds), successes=int(ok.sum()),
              rate=float(ok.mean()), mean_steps=float(steps[ok].mean()) if ok.any() else float("nan"),
              failed=seeds[~ok].tolist(), wall_s=time.time() - t0, by_object=_by_object(task_name, choice, ok))


#: Humanoid tasks: ``choice[0]`` is the object (``tasks._HU_OBJECTS`` order).
_HUMANOID_OBJECTS = ("bread", "carton")


def _by_object(task_name: str, choice: np.ndarray, ok: np.ndarray) -> dict:
  """``{object: (successes, episodes)}`` for the humanoid tasks (choice slot 0), else empty."""
  if tasks.get_task(task_name).family != "humanoid":
    return {}
  return {o: (int(ok[choice[:, 0] == k].sum()), int((choice[:, 0] == k).sum()))
          for k, o in enumerate(_HUMANOID_OBJECTS)}


def table(rows: list[dict]) -> str:
  by_obj = any(r.get("by_object") for r in rows)
  lines = ["| embodiment | task | episodes | successes | rate | mean steps |" + (" per object |" if by_obj else ""),
           "|---|---|---:|---:|---:|---:|" + ("---|" if by_obj else "")]
  for r in rows:
    cell = ", ".join(f"{o} {k}/{n}" for o, (k, n) in r.get("by_object", {}).items())
    lines.append(f"| {r['embodiment']} | {r['task']} | {r['episodes']} | {r['successes']} | {r['rate']:.1%} | "
                 f"{r['mean_steps']:.1f} |" + (f" {cell} |" if by_obj else ""))
  return "\n".join(lines)


def main(argv=None):
  ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  ap.add_argument("--embodiments", default="panda,human_hand")
  ap.add_argument("--tasks", default="", help="comma-separated; default: every task with a plan")
  ap.add_argument("--seeds", type=int, default=200)
  ap.add_argument("--seed-offset", type=int, default=0)
  ap.add_argument("--batch", type=int, default=50)
  ap.add_argument("--image-size", type=int, default=8)
  ap.add_argument("--start-noise", type=float, default=0.0, metavar="RAD", help="random arm start poses (+-RAD)")
  ap.add_argument("--action-noise", type=float, default=0.0, metavar="RAD", help="noise on the executed arm targets")
  ap.add_argument("--out", default="", help="write the markdown table here")
  ap.add_argument("--show-failed", action="store_true")
  args = ap.parse_args(argv)
  seeds = np.arange(args.seed_offset, args.seed_offset + args.seeds)
  wanted = [t for t in args.tasks.split(",") if t]
  rows = []
  for emb in args.embodiments.split(","):
    names = wanted or [t.name for t in tasks.tasks_for(emb)]
    for name in names:
      try:
        experts.get_plan(name, emb)
      except KeyError:
        print(f"skip {emb}/{name}: no plan", file=sys.stderr)
        continue
      r = rate(emb, name, seeds, args.batch, args.image_size, start_noise_rad=args.start_noise,
               action_noise_rad=args.action_noise)
      rows.append(r)
      print(f"{emb}/{name}: {r['successes']}/{r['episodes']} ({r['wall_s']:.0f} s)"
            + (f" failed seeds {r['failed']}" if args.show_failed and r["failed"] else ""), file=sys.stderr,
            flush=True)
  md = table(rows)
  print(md)
  if args.out:
    head = (f"# Scripted expert success (C MuJoCo backend, CPU)\n\n"
            f"Seeds {seeds[0]}..{seeds[-1]} per task, batches of {args.batch}; episode ends after "
            f"{experts.DEFAULT_SETTLE_STEPS} consecutive successful steps in the plan's last phase.\n"
            f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores.\n"
            f"Start noise {args.start_noise} rad, action noise {args.action_noise} rad.\n"
            f"Command: `python experiments/expert_success.py {' '.join(sys.argv[1:] if argv is None else argv)}`\n\n")
    pathlib.Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    pathlib.Path(args.out).write_text(head + md + "\n")


if __name__ == "__main__":
  main()
