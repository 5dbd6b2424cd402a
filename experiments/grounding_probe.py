"""Does a checkpoint look? Held-out grounding and decision-frame motion metrics, as a table.

    python experiments/grounding_probe.py --ckpt runs/train/stage3 \
        [--embodiments panda,aloha,gr1] [--renders 50] \
        [--motion panda:pick_cube] [--episodes 20] [--data runs/data/default] [--t 0] [--json out.json]

Grounding (every checkpoint that has a grounding head): per embodiment and
task, on ``--renders`` fresh reset-only layouts per task from held-out seeds,
the error of the predicted named-object position in view 0's camera frame,
the share within 2 cm and the share nearer the named object than any other
object. Motion (``--motion EMB:TASK``, a checkpoint trained past stage 0):
``--episodes`` expert episodes from held-out seeds at frame ``--t``: the
chunk-end Δp1 error beside predict-the-mean and nearest-neighbour-on-proprio
baselines fitted on that task's episodes in ``--data``, the named-object rate
(and its ceiling, the true chunk end's), and how far the prediction moves when
the image, the instruction or proprio comes from another episode.
See :mod:`ucag_jax.eval.probe`.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  ap.add_argument("--ckpt", required=True, help="checkpoint file or stage directory")
  ap.add_argument("--embodiments", default="panda,aloha,gr1", help="grounding probe embodiments ('' to skip)")
  ap.add_argument("--renders", type=int, default=50, help="held-out renders per task")
  ap.add_argument("--motion", default="", help="EMB:TASK for the motion probe (e.g. panda:pick_cube)")
  ap.add_argument("--episodes", type=int, default=20, help="held-out expert episodes for the motion probe")
  ap.add_argument("--data", default="runs/data/default", help="training store (baselines of the motion probe)")
  ap.add_argument("--t", type=int, default=0, help="frame of the motion probe")
  ap.add_argument("--json", default="", help="also write the results here")
  args = ap.parse_args(argv)

  from ucag_jax.eval import policies, probe  # noqa: PLC0415
  from ucag_jax.train import checkpoint as ckpt_lib  # noqa: PLC0415
  try:
    params, cfg, path = policies.load_checkpoint(args.ckpt)
  except ckpt_lib.CheckpointError as e:
    print(f"error: {e}", file=sys.stderr)
    return 1
  results = {"ckpt": path}
  embs = [e for e in args.embodiments.split(",") if e]
  if embs:
    if "ground_head" not in params:
      print(f"{path} has no grounding head (trained before stage 0 existed): skipping the grounding probe",
            file=sys.stderr)
    else:
      rep = probe.grounding_report(params, cfg, embs, n_per_task=args.renders)
      results["grounding"] = rep
      print(f"\n## Grounding on held-out renders ({args.renders} per task), {path}\n")
      print("| embodiment | task | n | error mean (cm) | median (cm) | within 2 cm | right object |")
      print("|---|---|---:|---:|---:|---:|---:|")
      for emb, r in rep.items():
        for task, s in r.items():
          print(f"| {emb} | {task} | {s['n']} | {100 * s['err_m_mean']:.2f} | {100 * s['err_m_median']:.2f} | "
                f"{100 * s['within_2cm']:.1f} % | {100 * s['right_object']:.1f} % |")
  if args.motion:
    emb, task = args.motion.split(":")
    eps = probe.heldout_episodes(emb, task, args.episodes, image_size=cfg.image_size)
    train = []
    try:
      from ucag_jax.data import store  # noqa: PLC0415
      ds = store.open_dataset(args.data)
      train = [ds.read(e) for e in ds.episodes if e.embodiment == emb and e.task == task]
    except Exception as e:  # noqa: BLE001 - no store: leave-one-out baselines, said below
      print(f"no training store at {args.data} ({e}); the mean baseline is leave-one-out", file=sys.stderr)
    m = probe.motion_report(params, cfg, eps, train, t=args.t)
    results["motion"] = {"embodiment": emb, "task": task, "train_episodes": len(train), **m}
    print(f"\n## Motion head at t = {args.t} on {m['n']} held-out {emb} {task} episodes "
          f"(baselines from {len(train)} training episodes)\n")
    print("| chunk-end Δp1 error (cm) | mean baseline (cm) | NN-on-proprio (cm) | named-object rate | "
          "true chunk end's rate | moves with image (cm) | with instruction (cm) | with proprio zeroed (cm) | "
          "grounding head error (cm) |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    c = lambda x: f"{100 * x:.1f}" if np.isfinite(x) else "—"  # noqa: E731
    print(f"| {c(m['err_m'])} | {c(m['err_mean_baseline_m'])} | {c(m['err_nn_baseline_m'])} | "
          f"{100 * m['named_rate']:.0f} % | {100 * m['named_rate_true']:.0f} % | {c(m['move_image_m'])} | "
          f"{c(m['move_text_m'])} | {c(m['move_proprio_m'])} | {c(m['ground_err_m'])} |")
  if args.json:
    with open(args.json, "w") as f:
      json.dump(results, f, indent=1)
  return 0


if __name__ == "__main__":
  sys.exit(main())
