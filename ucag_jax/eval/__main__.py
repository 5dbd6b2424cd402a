"""``python -m ucag_jax.eval``: closed-loop evaluation of a checkpoint on the suites.

::

  python -m ucag_jax.eval [--ckpt PATH] [--suite all|NAME[,NAME]] [--backend c|mjx] [--full]
      [--episodes N] [--mode learned|analytic|oracle] [--k 5] [--max-steps N] [--videos 1] [--out DIR]
      [--part I/N [--claims DIR]] [--chunk N | --per-item]
  python -m ucag_jax.eval --merge DIR [DIR ...] [--out DIR]

By default all chosen items of one embodiment (every suite of that robot) run as one batch
(:func:`ucag_jax.eval.batch.evaluate_suite`; ``--one-batch`` says so explicitly): the task, the
perturbation and the step limit are per-episode data, so the reset, the observation and (MJX) the
episode compile once per embodiment, in chunks of ``--chunk`` episodes; the success counts are the
per-item path's for the same seeds (tested on both backends). A row's ``seconds`` is then its share
(by episodes) of its embodiment's wall time. ``--per-item`` runs the items one at a time instead
(one compile per item and step limit), as ``--claims`` does. With
``JAX_COMPILATION_CACHE_DIR`` set (``make eval-mjx`` sets it) a repeat run loads the compiled
programs instead of compiling them.

``--part I/N`` evaluates the I-th of N contiguous blocks of the items (0-based), so N processes
(on several GPUs or CPU sets) share a run; ``--merge`` joins their ``rows.json``
into one report. With ``--claims DIR`` (one directory for all N, on one machine) a
process that finishes its block goes on with the others' items that nobody has
started, from the end backwards: each item is taken under a lock
``DIR/<item>.lock`` and marked ``DIR/<item>.done`` once its row is written, so
every item is evaluated once and the slowest block no longer sets the wall time.

Default (quick) size: :data:`suites.QUICK_EPISODES` episode(s) per item, the
perturbation suite on its first task only, the task family's own step limit — sized for a 2-core CPU in about 10 minutes over every suite. ``--full``:
:data:`suites.FULL_EPISODES` per item, every perturbed task, the task's full
step limit. Writes ``runs/eval/<stamp>/report.md``, ``success.png``, mp4s.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import sys
import time

import numpy as np

from ucag_jax import _parts

DEFAULT_CKPT = "assets/checkpoints/reference.npz"
FALLBACK_CKPT = "runs/train/stage3"
QUICK_MAX_STEPS = None  # the task family's own limit: the experts need up to 166 steps
QUICK_EPISODES = 1


def resolve_ckpt(path: str | None) -> str:
  """``--ckpt``, else the reference checkpoint, else ``runs/train/stage3``; a clear error if none."""
  if path:
    if not os.path.exists(path):
      raise SystemExit(f"checkpoint {path} does not exist (pass CKPT= / --ckpt a step_*.npz or its directory)")
    return path
  for p in (DEFAULT_CKPT, FALLBACK_CKPT):
    if os.path.exists(p) and (os.path.isfile(p) or any(f.endswith(".npz") for f in os.listdir(p))):
      return p
  raise SystemExit(f"no checkpoint: neither {DEFAULT_CKPT} nor {FALLBACK_CKPT} holds one; run "
                   "`make train STAGE=3` or pass CKPT=PATH (or --mode oracle to check the harness)")


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(prog="python -m ucag_jax.eval", description=__doc__,
                               formatter_class=argparse.RawDescriptionHelpFormatter)
  ap.add_argument("--ckpt", default=None)
  ap.add_argument("--suite", default="all")
  ap.add_argument("--backend", default=None, choices=("c", "mjx"))
  ap.add_argument("--full", action="store_true")
  ap.add_argument("--episodes", type=int, default=None)
  ap.add_argument("--tasks", default=None, help="comma-separated task names: only these items of the suites")
  ap.add_argument("--mode", default=None, choices=("learned", "analytic", "oracle"),
                  help="default: the checkpoint's recorded eval_mode (config['eval_mode']), else learned")
  ap.add_argument("--k", type=int, default=5, help="chunk steps executed before re-planning (learned modes)")
  ap.add_argument("--max-steps", type=int, default=None)
  ap.add_argument("--videos", type=int, default=1, help="episodes per item written as mp4")
  ap.add_argument("--image-size", type=int, default=None, help="oracle mode only (default 64)")
  ap.add_argument("--out", default=None)
  ap.add_argument("--part", default=None, help="I/N: this process evaluates the I-th of N blocks of items")
  ap.add_argument("--claims", default=None, metavar="DIR",
                  help="with --part: a directory shared by the N processes; each takes over unstarted items of "
                       "the others once its block is done")
  ap.add_argument("--one-batch", action="store_true",
                  help="every item of one embodiment as one batch (one compile per embodiment; the default)")
  ap.add_argument("--per-item", action="store_true",
                  help="one item at a time (one compile per item; what --claims uses)")
  ap.add_argument("--chunk", type=int, default=None, help="one batch: episodes per compiled call "
                  "(default batch.DEFAULT_CHUNK)")
  ap.add_argument("--merge", nargs="+", default=None, metavar="DIR",
                  help="join finished runs' rows.json into one report (no evaluation)")
  a = ap.parse_args(argv)
  from ucag_jax import _jaxcache  # noqa: PLC0415
  _jaxcache.configure()  # $JAX_COMPILATION_CACHE_DIR, small programs too
  if a.merge:
    return merge(a.merge, a.out)
  part = parse_part(a.part) if a.part else (0, 1)
  if a.claims and not a.part:
    raise SystemExit("--claims needs --part I/N (it shares the items of N processes)")
  if a.one_batch and a.claims:
    raise SystemExit("--one-batch runs each embodiment's items as one batch; --claims hands out single items: "
                     "use --part I/N alone")
  if a.one_batch and a.per_item:
    raise SystemExit("--one-batch and --per-item exclude each other")
  a.one_batch = not (a.per_item or a.claims)
  if a.chunk is not None and (not a.one_batch or a.chunk < 1):
    raise SystemExit("--chunk N (N >= 1) goes with one batch per embodiment (not --per-item / --claims)")

  from tqdm import tqdm  # noqa: PLC0415
  from ucag_jax.eval import policies, report, suites  # noqa: PLC0415
  from ucag_jax.sim import envs  # noqa: PLC0415

  chosen = suites.resolve(a.suite)
  params = cfg = None
  ckpt = "-"
  if a.mode != "oracle":  # (None: read from the checkpoint below)
    from ucag_jax.train import checkpoint as ckpt_lib  # noqa: PLC0415
    try:
      ckpt_path = resolve_ckpt(a.ckpt)
      params, cfg, ckpt = policies.load_checkpoint(ckpt_path)
    except ckpt_lib.CheckpointError as e:  # a missing or damaged checkpoint: one line, no traceback
      print(f"eval: error: {e}", file=sys.stderr)
      return 1
    if a.mode is None:  # the mode the checkpoint says it works in (e.g. no trained translator yet)
      rec = (ckpt_lib.read_meta(ckpt).get("config") or {}).get("eval_mode", {})
      a.mode = rec.get("mode", "learned") if isinstance(rec, dict) else "learned"
      if a.mode != "learned":
        print(f"eval: mode {a.mode}, as {ckpt} records: {rec.get('why', '')}", file=sys.stderr)
  size = cfg.image_size if cfg is not None else (a.image_size or 64)
  n_ep = a.episodes or (suites.FULL_EPISODES if a.full else QUICK_EPISODES)
  max_steps = a.max_steps or (None if a.full else QUICK_MAX_STEPS)
  backend = a.backend or envs.default_backend()
  work = []
  for s in chosen:
    items = s.items
    if s.name == "perturb" and not a.full:
      first = items[0].task
      items = tuple(i for i in items if i.task == first)
    if a.tasks:
      items = tuple(i for i in items if i.task in a.tasks.split(","))
    work += [(s.name, i) for i in items]
  if not work:
    raise SystemExit(f"no suite item matches --suite {a.suite} --tasks {a.tasks}")
  n_own = len(_parts.block(work, *part))
  work = _parts.steal_order(work, *part) if a.claims else _parts.block(work, *part)
  out = a.out or os.path.join("runs", "eval", report.stamp())
  os.makedirs(out, exist_ok=True)
  print(f"eval: {n_own} items x {n_ep} episode(s){' (then unstarted items of the other parts)' if a.claims else ''}, "
        f"backend {backend}, mode {a.mode}, "
        f"max steps {max_steps or 'task default'} ({'full' if a.full else 'quick: pass --full / FULL=1 for 50 episodes'}), "
        f"checkpoint {ckpt}, out {out}" + (f", part {part[0]}/{part[1]}" if a.part else ""), flush=True)
  meta = {"checkpoint": ckpt, "mode": a.mode, "backend": backend, "episodes per item": n_ep,
          "size": "full" if a.full else "quick (few episodes; --full for 50 per item)",
          "max control steps": max_steps or "task default (rollout.MAX_STEPS)", "k (steps per chunk)":
          1 if a.mode == "oracle" else a.k, "image size": size}
  env_cache, pol_cache, rows = {}, {}, []
  bar = tqdm(total=n_own * n_ep, unit="ep", dynamic_ncols=True)
  if a.one_batch:
    meta["batching"] = "one batch per embodiment (--one-batch)"
    _evaluate_one_batch(a, work, params, cfg, backend, size, n_ep, max_steps, out, rows, meta, bar)
  for k, (suite_name, item) in enumerate(() if a.one_batch else work):  # item by item
    key = _file_key(suite_name, item)
    done_mark = os.path.join(a.claims, key + ".done") if a.claims else None
    if done_mark and os.path.exists(done_mark):  # another part evaluated it
      continue
    with (_parts.claim(os.path.join(a.claims, key + ".lock")) if a.claims else contextlib.nullcontext(True)) as held:
      if not held or (done_mark and os.path.exists(done_mark)):  # another part has it, or just finished it
        continue
      if k >= n_own:
        bar.total += n_ep
        bar.refresh()
      _evaluate_item(a, suite_name, item, env_cache, pol_cache, params, cfg, backend, size, n_ep, max_steps, out,
                     rows, meta, bar)
      if done_mark:
        open(done_mark, "w").close()
  bar.close()
  path = report.write_report(out, rows, meta)
  print(open(path).read().split("![")[0])
  print(f"report: {path}")
  return 0


def _file_key(suite_name: str, item) -> str:
  """A file-name stem for one suite item (its videos, its claim)."""
  return f"{suite_name}_{item.name.replace('/', '_').replace('+', '_').replace('@', '')}"


def _evaluate_item(a, suite_name, item, env_cache, pol_cache, params, cfg, backend, size, n_ep, max_steps, out,
                   rows, meta, bar):
  """One suite item: its episodes, its row (``rows.json`` rewritten), its videos."""
  from ucag_jax.eval import policies, report, rollout  # noqa: PLC0415
  from ucag_jax.sim import envs, tasks  # noqa: PLC0415
  ekey = (item.embodiment, item.task)
  if ekey not in env_cache:
    env_cache[ekey] = envs.Env(item.embodiment, tasks.get_task(item.task), backend=backend, image_size=size)
  env = env_cache[ekey]
  pkey = ekey if a.mode == "oracle" else "learned"  # one learned policy (one jit) for every env
  if pkey not in pol_cache:
    pol_cache[pkey] = (policies.OraclePolicy(env) if a.mode == "oracle"
                       else policies.LearnedPolicy(params, cfg, a.mode, k=a.k))
  pol = pol_cache[pkey]
  bar.set_description(f"{suite_name}:{item.name}")
  t0 = time.time()
  res = rollout.evaluate(env, pol, item.seeds(n_ep), perturbation=item.perturbation, max_steps=max_steps,
                         n_video=a.videos)
  rows.append(report.Row(suite_name, item.embodiment, item.task, item.family, int(res.success.sum()), n_ep,
                         int(res.final_success.sum()), time.time() - t0))
  report.write_rows(out, rows, meta)  # an interrupted run keeps the items it finished
  _write_videos(a, out, suite_name, item, res, env, n_ep)
  bar.update(n_ep)


def _write_videos(a, out, suite_name, item, res, env, n_ep):
  from ucag_jax.eval import report  # noqa: PLC0415
  for b in range(min(a.videos, n_ep)):
    name = f"{_file_key(suite_name, item)}_ep{b}.mp4"
    report.write_video(os.path.join(out, name), res.video, b, res.fps, env.robot.arm_valid,
                       f"{item.task} {'ok' if res.success[b] else 'fail'}")


def _evaluate_one_batch(a, work, params, cfg, backend, size, n_ep, max_steps, out, rows, meta, bar):
  """``--one-batch``: each embodiment's items of ``work`` in one :func:`batch.evaluate_suite` call; ``rows`` in
  ``work``'s order (``rows.json`` rewritten after each embodiment)."""
  from ucag_jax.eval import batch, policies, report  # noqa: PLC0415
  learned = None if a.mode == "oracle" else policies.LearnedPolicy(params, cfg, a.mode, k=a.k)
  groups: dict[str, list[int]] = {}
  for n, (_, item) in enumerate(work):
    groups.setdefault(item.embodiment, []).append(n)
  done: dict[int, report.Row] = {}
  for emb, idx in groups.items():
    env = batch.suite_env(emb, backend=backend, image_size=size)
    pol = batch.SwitchOracle(env) if learned is None else learned
    bar.set_description(f"{emb}: {len(idx)} items in one batch")
    t0 = time.time()
    results = batch.evaluate_suite(env, pol, [work[n][1] for n in idx], n_ep, max_steps=max_steps,
                                   chunk_size=a.chunk or batch.DEFAULT_CHUNK, n_video=a.videos, progress=bar.update)
    share = (time.time() - t0) / len(idx)  # every item has n_ep episodes
    for n, res in zip(idx, results):
      suite_name, item = work[n]
      done[n] = report.Row(suite_name, item.embodiment, item.task, item.family, int(res.success.sum()), n_ep,
                           int(res.final_success.sum()), share)
      _write_videos(a, out, suite_name, item, res, env, n_ep)
    rows[:] = [done[n] for n in sorted(done)]
    report.write_rows(out, rows, meta)  # an interrupted run keeps the embodiments it finished


def parse_part(text: str) -> tuple[int, int]:
  """``"I/N"`` → ``(I, N)``; exits with the expected form otherwise."""
  try:
    return _parts.parse(text)
  except ValueError as e:
    raise SystemExit(f"--{e}") from None


def merge(dirs, out: str | None) -> int:
  """Join the ``rows.json`` of ``dirs`` (``--part`` runs of one evaluation) into one report."""
  from ucag_jax.eval import report  # noqa: PLC0415
  rows, metas = [], []
  for d in dirs:
    try:
      r, m = report.read_rows(d)
    except (FileNotFoundError, ValueError) as e:
      raise SystemExit(f"--merge: {e}") from None
    rows += r
    metas.append(m)
  keys = ("checkpoint", "mode", "backend", "episodes per item", "image size")
  for d, m in zip(dirs[1:], metas[1:]):
    diff = [k for k in keys if m.get(k) != metas[0].get(k)]
    if diff:
      raise SystemExit(f"--merge: {d} was run with other settings ({', '.join(diff)}) than {dirs[0]}")
  out = out or os.path.join("runs", "eval", report.stamp() + "-merged")
  os.makedirs(out, exist_ok=True)
  for d in dirs:  # videos come along
    for f in os.listdir(d):
      if f.endswith(".mp4"):
        shutil.copy2(os.path.join(d, f), os.path.join(out, f))
  order = _item_order()  # the suites' own order, whatever the parts were
  rows.sort(key=lambda r: order.get((r.suite, r.embodiment, r.task, r.family), len(order)))
  meta = {**metas[0], "merged from": ", ".join(dirs)}
  path = report.write_report(out, rows, meta)
  print(open(path).read().split("![")[0])
  print(f"report: {path}")
  return 0


def _item_order() -> dict:
  from ucag_jax.eval import suites  # noqa: PLC0415
  keys = [(s.name, i.embodiment, i.task, i.family) for s in suites.SUITES.values() for i in s.items]
  return {k: n for n, k in enumerate(keys)}


if __name__ == "__main__":
  sys.exit(main())
