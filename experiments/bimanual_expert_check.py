"""Success rates of the scripted bimanual (aloha, arx) and humanoid (gr1) experts, C MuJoCo backend (CPU).

    python experiments/bimanual_expert_check.py --embodiments aloha arx gr1 --seeds 200 \
        --out experiments/results/expert_success_bimanual_cpu.md

For each embodiment and each task of its family with an expert plan
(:mod:`ucag_jax.experts.plans`): seeds ``seed0 .. seed0 + seeds - 1``
(``experts.seed_keys``) in batches of ``--batch``
(:func:`ucag_jax.experts.success_rate`). Each batch is one
:func:`ucag_jax.experts.run` (``record=False``): the plan is vmapped over
the batch, every control step goes through
:func:`ucag_jax.experts.controller.robot_command` (``Controller.step``), and an
episode ends once the task's check has held for ``settle_steps`` steps in the
plan's last phase or at ``phase_end[-1]``; it succeeds if the check holds at
its end. Images are rendered at a small side (the experts read geometry only).

Prints a markdown table (embodiment, task, episodes, successes, rate, mean
control steps of the successful episodes) and the failed seeds of each row.
"""

from __future__ import annotations

import argparse
import os
import platform

os.environ.setdefault("JAX_PLATFORMS", "cpu")
if "--xla_cpu_use_fusion_emitters" not in os.environ.get("XLA_FLAGS", ""):
  os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_use_fusion_emitters=false").strip()

import numpy as np  # noqa: E402

from ucag_jax import experts  # noqa: E402
from ucag_jax.sim import tasks  # noqa: E402


def row(r: dict) -> str:
  return (f"| {r['embodiment']} | {r['task']} | {r['episodes']} | {r['successes']} | {r['rate']:.3f} | "
          f"{r['mean_steps']:.1f} |")


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  ap.add_argument("--embodiments", nargs="+", default=["aloha", "arx", "gr1"])
  ap.add_argument("--tasks", nargs="*", default=None, help="default: every task planned for the family")
  ap.add_argument("--seeds", type=int, default=200)
  ap.add_argument("--seed0", type=int, default=0)
  ap.add_argument("--batch", type=int, default=50)
  ap.add_argument("--out", default=None, help="write the table (markdown) here")
  args = ap.parse_args(argv)
  header = ["| embodiment | task | episodes | successes | rate | mean steps |", "|---|---|---:|---:|---:|---:|"]
  print("\n".join(header), flush=True)
  results = []
  seeds = np.arange(args.seed0, args.seed0 + args.seeds)
  for emb in args.embodiments:
    names = [n for n in (args.tasks or [t.name for t in tasks.tasks_for(emb)]) if experts.has_plan(n, emb)]
    for name in names:
      r = experts.success_rate(emb, name, seeds, args.batch, image_size=8, backend="c")
      results.append(r)
      print(row(r), f"  ({r['wall_s']:.0f} s; failed seeds: {r['failed']})", flush=True)
  if args.out:
    with open(args.out, "w") as f:
      f.write(f"# Scripted bimanual / humanoid experts: success over seeds {seeds[0]}-{seeds[-1]}\n\n"
              f"C MuJoCo backend on CPU ({platform.processor() or platform.machine()}), "
              f"`python experiments/bimanual_expert_check.py --seeds {args.seeds} --batch {args.batch}`. "
              "Success: the task's check at the episode's end (`experts.run`); mean steps: control steps "
              "(20 Hz) of the successful episodes.\n\n")
      f.write("\n".join(header + [row(r) for r in results]) + "\n\n")
      for r in results:
        if r["failed"]:
          shown = r["failed"] if len(r["failed"]) <= 20 else r["failed"][:20] + ["..."]
          f.write(f"- {r['embodiment']} / {r['task']}: {len(r['failed'])} failed, seeds {shown}\n")
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
