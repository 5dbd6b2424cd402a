"""A fingerprint of the scripted experts' behaviour: one sha256 per (embodiment, task), C MuJoCo backend.

    python experiments/expert_fingerprint.py > /tmp/fp.txt

For every (embodiment, task) with an expert plan, one batch of fixed seeds
(``--seeds`` per task from 0, gr1 from 2000) is rolled with ``record=True``
and turned into episodes (``to_episodes``). The line of a task holds the
successes and a sha256 over, per episode, its frame count, first success
step and success, the recorded joint targets ``ctrl_80``, ``qpos`` and
mocap poses of its frames, and over every successful episode's schema
arrays (commands, γ labels, anchors, proprio, keypoints, images ...). Two
extra lines roll panda pick_cube with random start poses and with action
noise (the DART labels). A restructure that keeps behaviour leaves the
output byte-identical (issue 20's evidence; compare with ``diff``).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys

os.environ.setdefault("JAX_PLATFORMS", "cpu")
if "--xla_cpu_use_fusion_emitters" not in os.environ.get("XLA_FLAGS", ""):
  os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_use_fusion_emitters=false").strip()

import numpy as np  # noqa: E402

from ucag_jax import embodiments  # noqa: E402
from ucag_jax import experts  # noqa: E402
from ucag_jax.sim import envs  # noqa: E402
from ucag_jax.sim import tasks  # noqa: E402

_EMBODIMENTS = ("panda", "human_hand", "aloha", "arx", "gr1")
_SEED0 = {"gr1": 2000}
_IMAGE_SIZE = 8


def _update(h, a) -> None:
  a = np.ascontiguousarray(np.asarray(a))
  h.update(f"{a.dtype.str}{a.shape}".encode())
  h.update(a.tobytes())


def fingerprint(embodiment: str, task_name: str, seeds: np.ndarray, **run_kw) -> str | None:
  """``"<emb> <task> <kw> ok k/n sha256"`` of one batch (see the module docstring); None: no plan."""
  env = envs.Env(embodiment, tasks.get_task(task_name), backend="c", image_size=_IMAGE_SIZE)
  try:
    expert = experts.Expert(env)
  except KeyError:  # no expert plan for this task on this embodiment
    return None
  res = experts.run(env, experts.seed_keys(seeds), seeds=seeds, expert=expert, **run_kw)
  h = hashlib.sha256()
  fr = res.frames
  for b in range(len(seeds)):
    T = int(res.n_frames[b])
    _update(h, [T, int(res.success_step[b]), int(res.success[b])])
    for k in ("ctrl_80", "qpos", "mocap_pos", "mocap_quat", "p1_world", "gripper"):
      _update(h, fr[k][b, :T])
    if "label_80" in fr:
      _update(h, fr["label_80"][b, :T - 1])
  episodes, n_failed = experts.to_episodes(env, res, expert=expert)
  for ep in episodes:
    h.update(repr((ep.meta.instruction, ep.meta.paraphrases, ep.meta.seed, ep.meta.named_objects,
                   ep.meta.camera_moves)).encode())
    for name in sorted(vars(ep)):
      v = getattr(ep, name)
      if isinstance(v, np.ndarray):
        h.update(name.encode())
        _update(h, v)
  kw = ",".join(f"{k}={v}" for k, v in sorted(run_kw.items())) or "-"
  return f"{embodiment} {task_name} {kw} ok {len(episodes)}/{len(seeds)} failed {n_failed} {h.hexdigest()}"


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  ap.add_argument("--seeds", type=int, default=10)
  ap.add_argument("--embodiments", default=",".join(_EMBODIMENTS))
  args = ap.parse_args(argv)
  for emb in args.embodiments.split(","):
    embodiments.get(emb)
    seeds = np.arange(_SEED0.get(emb, 0), _SEED0.get(emb, 0) + args.seeds)
    for task in tasks.tasks_for(emb):
      line = fingerprint(emb, task.name, seeds)
      if line is not None:
        print(line, flush=True)
      print(f"  done {emb}/{task.name}", file=sys.stderr, flush=True)
  if "panda" in args.embodiments.split(","):
    seeds = np.arange(args.seeds)
    print(fingerprint("panda", "pick_cube", seeds, start_noise_rad=0.3), flush=True)
    print(fingerprint("panda", "pick_cube", seeds, action_noise_rad=0.01), flush=True)
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
