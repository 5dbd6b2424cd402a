"""Success rate of the scripted experts (C MuJoCo backend), one row per embodiment and task.

    python experiments/expert_success.py --embodiments panda,human_hand --seeds 200
    python experiments/expert_success.py --embodiments panda --seeds 40 --start-noise 0.3

``--start-noise RAD`` starts every episode from a random arm pose near home
(``ucag_jax.experts.run``'s ``start_noise_rad``), ``--action-noise RAD`` perturbs the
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

os.environ.setdefault("JAX_PLATFORMS", "cpu")
if "--xla_cpu_use_fusion_emitters" not in os.environ.get("XLA_FLAGS", ""):
  os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_use_fusion_emitters=false").strip()

import numpy as np  # noqa: E402

from ucag_jax import experts  # noqa: E402
from ucag_jax.experts import success  # noqa: E402
from ucag_jax.sim import tasks  # noqa: E402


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
      if not experts.has_plan(name, emb):
        print(f"skip {emb}/{name}: no plan", file=sys.stderr)
        continue
      r = experts.success_rate(emb, name, seeds, args.batch, args.image_size, start_noise_rad=args.start_noise,
                               action_noise_rad=args.action_noise)
      rows.append(r)
      print(f"{emb}/{name}: {r['successes']}/{r['episodes']} ({r['wall_s']:.0f} s)"
            + (f" failed seeds {r['failed']}" if args.show_failed and r["failed"] else ""), file=sys.stderr,
            flush=True)
  md = success.table(rows)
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
