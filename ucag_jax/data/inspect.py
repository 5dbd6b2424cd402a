"""Look at a dataset: counts, hours, labels, skipped inputs, and frames with the anchors drawn.

::

  python -m ucag_jax.data.inspect PATH [--format store|robomimic|lerobot|egodex]
      [--calib CALIB.json] [--mapping MAPPING.json] [--check size|hash|full]
      [--frames N --out DIR] [--json]

``PATH`` is an episode store root (:mod:`ucag_jax.data.store`; the default
when it holds ``index.json``) or, with ``--format``, an input of one of the
adapters (:mod:`ucag_jax.data.adapters`; ``--format auto`` guesses from the
files). It prints the number of episodes, frames and hours (frames / fps),
the counts per domain, embodiment and task, how many episodes carry each
label (rgb, depth, qpos, commands, J, keypoints) and in what proportion, and
what was skipped (shards of a store, files / demos / episodes of an adapter,
with reasons). ``--frames N --out DIR`` writes N PNGs (opencv), spread over
the first episodes: every view side by side with p0 (filled orange) and p1
(magenta ring) of each present arm projected through that view's
``T_world_cam`` and ``K``. ``--calib`` is a calibration JSON
(:class:`~ucag_jax.data.adapters.Calibration`; without it the adapters use a
placeholder); ``--mapping`` a LeRobot mapping JSON (``{"embodiment": "panda",
"state_slots": {"0": 0, ...}, "action_slots": {...}}``).
"""

from __future__ import annotations

import argparse
import collections
import json
import pathlib
import sys
from typing import Iterable, Optional, Sequence

import numpy as np

from ucag_jax.data import schema
from ucag_jax.data import store

P0_BGR = (0, 140, 255)  # orange
P1_BGR = (255, 0, 255)  # magenta
LABELS = ("rgb", "depth", "qpos", "commands", "J", "keypoints")
_MIN_VIEW_PX = 256


def summarize(entries: Sequence[store.EpisodeEntry]) -> dict:
  """Counts, hours and label availability of index entries (JSON-serialisable)."""
  n = len(entries)
  frames = sum(e.length for e in entries)
  hours = sum(e.length / e.fps for e in entries if e.fps > 0) / 3600.0
  attr = {"rgb": "has_rgb", "depth": "has_depth", "qpos": "has_qpos", "commands": "has_commands",
          "J": "has_J", "keypoints": "has_keypoints"}
  labels = {}
  for lab in LABELS:
    k = sum(bool(getattr(e, attr[lab])) for e in entries)
    labels[lab] = {"episodes": k, "proportion": k / n if n else 0.0}
  count = lambda key: dict(collections.Counter(getattr(e, key) for e in entries).most_common())
  return {"episodes": n, "frames": frames, "hours": hours, "by_domain": count("domain"),
          "by_embodiment": count("embodiment"), "by_task": count("task"), "by_source": count("source"),
          "labels": labels, "success": sum(e.success for e in entries)}


def format_summary(title: str, s: dict, skipped: Sequence[tuple], notes: Sequence[str] = ()) -> str:
  """The human-readable report of :func:`summarize` plus skipped inputs ``(what, reason)``."""
  n = s["episodes"]
  pct = lambda k: f"{k} ({100.0 * k / n:.0f}%)" if n else str(k)
  lines = [title, f"episodes: {n}   frames: {s['frames']}   hours: {s['hours']:.4g}   "
           f"successful: {s['success']}"]
  for key, label in (("by_domain", "domain"), ("by_embodiment", "embodiment"), ("by_task", "task"),
                     ("by_source", "source")):
    lines.append(f"per {label}: " + (", ".join(f"{k} {pct(v)}" for k, v in s[key].items()) or "-"))
  lines.append("labels: " + ", ".join(f"{lab} {v['episodes']}/{n} ({100 * v['proportion']:.0f}%)"
                                      for lab, v in s["labels"].items()))
  lines.append(f"skipped: {len(skipped)}")
  lines += [f"  {what}: {reason}" for what, reason in skipped]
  lines += [f"note: {t}" for t in notes]
  return "\n".join(lines)


# ---- frames ------------------------------------------------------------------------------------
def project_anchors_px(ep: schema.Episode, t: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """Pixels of p0, p1 of both arms in every view at frame t.

  Returns:
    ``uv (K, 2, 2, 2)`` (view, anchor p0/p1, arm, uv), ``ok (K, 2, 2)`` (in front,
    arm present, xyz channel valid).
  """
  from ucag_jax.data.adapters import _common as C
  pts = np.stack([ep.p0_world[t], ep.p1_world[t]])  # (2 anchors, 2 arms, 3)
  K = ep.n_views
  uv, front = C.project_px(ep.K[t], ep.T_world_cam[t], np.broadcast_to(pts.reshape(4, 3), (K, 4, 3)))
  ok = front.reshape(K, 2, 2) & (ep.arm_valid & ep.channel_valid[t, :, 0])[None, None]
  return uv.reshape(K, 2, 2, 2), ok


def draw_frame(ep: schema.Episode, t: int, scale: Optional[int] = None) -> np.ndarray:
  """BGR uint8 image of every view of frame ``t`` side by side, p0 / p1 drawn. ``(S*s, K*S*s, 3)``."""
  import cv2
  if ep.rgb is None:
    raise ValueError("the episode has no images (rgb is None)")
  S = int(ep.meta.image_size)
  s = scale or max(1, -(-_MIN_VIEW_PX // S))
  uv, ok = project_anchors_px(ep, t)
  views = []
  for k in range(ep.n_views):
    img = cv2.cvtColor(np.ascontiguousarray(ep.rgb[t, k]), cv2.COLOR_RGB2BGR)
    img = cv2.resize(img, None, fx=s, fy=s, interpolation=cv2.INTER_NEAREST)
    r = max(3, S * s // 64)
    for m in range(2):
      pa = tuple(int(round(v)) for v in uv[k, 0, m] * s)
      pb = tuple(int(round(v)) for v in uv[k, 1, m] * s)
      if ok[k, 0, m] and ok[k, 1, m]:
        cv2.line(img, pa, pb, (255, 255, 255), 1, cv2.LINE_AA)
      if ok[k, 0, m]:
        cv2.circle(img, pa, r, P0_BGR, -1, cv2.LINE_AA)
        cv2.circle(img, pa, r, (0, 0, 0), 1, cv2.LINE_AA)
      if ok[k, 1, m]:
        cv2.circle(img, pb, r, P1_BGR, 2, cv2.LINE_AA)
    name = ep.meta.camera_names[k] if k < len(ep.meta.camera_names) else f"view{k}"
    caption = f"{name} t={t}" + ("" if ep.view_valid[t, k] else " (invalid)")
    cv2.putText(img, caption, (4, img.shape[0] - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.4 * img.shape[0] / 256,
                (255, 255, 255), 1, cv2.LINE_AA)
    views.append(img)
  return np.concatenate(views, axis=1)


def frame_plan(lengths: Sequence[int], n: int) -> list[tuple[int, int]]:
  """``n`` (episode, frame) pairs spread over the first episodes (one episode per frame while they last)."""
  if not lengths or n <= 0:
    return []
  m = min(n, len(lengths))
  out = []
  for i in range(n):
    e = i % m
    j, per = i // m, -(-n // m)
    out.append((e, min(lengths[e] - 1, int((j + 0.5) / per * lengths[e]))))
  return out


def write_frames(episodes: Sequence[tuple[str, schema.Episode]], n: int, out: pathlib.Path) -> list[pathlib.Path]:
  """PNG files of :func:`frame_plan` frames of ``(name, episode)`` pairs; returns their paths."""
  import cv2
  out.mkdir(parents=True, exist_ok=True)
  with_images = [(nm, ep) for nm, ep in episodes if ep.rgb is not None]
  paths = []
  for e, t in frame_plan([ep.length for _, ep in with_images], n):
    nm, ep = with_images[e]
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in nm)
    p = out / f"{safe}_t{t:04d}.png"
    cv2.imwrite(str(p), draw_frame(ep, t))
    paths.append(p)
  return paths


# ---- sources -----------------------------------------------------------------------------------
def detect_format(path: pathlib.Path) -> str:
  """``store``, ``lerobot``, ``robomimic`` or ``egodex`` from what ``path`` holds."""
  if path.is_dir() and (path / store.INDEX_FILE).exists():
    return "store"
  if path.is_dir() and (path / "meta" / "info.json").exists():
    return "lerobot"
  files = [path] if path.is_file() else sorted(path.rglob("*.hdf5")) + sorted(path.rglob("*.h5"))
  import h5py
  for f in files[:20]:
    try:
      with h5py.File(f, "r") as h:
        if "data" in h:
          return "robomimic"
        if "transforms" in h:
          return "egodex"
        if "episodes" in h:
          return "store"
    except Exception:
      continue
  if path.is_dir() and list(path.glob("*.h5")):
    return "store"
  raise SystemExit(f"cannot tell the format of {path}; pass --format robomimic|lerobot|egodex|store")


def _adapter_stream(fmt: str, path: pathlib.Path, calib_path: Optional[str], mapping_path: Optional[str]):
  from ucag_jax.data import adapters
  calib = adapters.Calibration.load(calib_path) if calib_path else None
  if fmt == "robomimic":
    from ucag_jax.data.adapters import robomimic
    return robomimic.iter_episodes(path, calib)
  if fmt == "egodex":
    from ucag_jax.data.adapters import egodex
    return egodex.iter_episodes(path)
  from ucag_jax.data.adapters import lerobot
  if mapping_path:
    d = json.loads(pathlib.Path(mapping_path).read_text())
    for k in ("state_slots", "action_slots"):
      d[k] = {int(a): int(b) for a, b in d.get(k, {}).items()}
    mapping = lerobot.LeRobotMapping(**d)
  else:
    mapping = lerobot.LeRobotMapping(embodiment="lerobot_robot", family="single_arm", state_slots={})
  return lerobot.iter_episodes(path, mapping, calib)


def inspect_path(path, fmt: str = "auto", calib: Optional[str] = None, mapping: Optional[str] = None,
                 check: str = "hash", frames: int = 0, out: Optional[str] = None) -> dict:
  """Everything the CLI prints, as a dict (plus ``"text"``, the printed report, and ``"pngs"``)."""
  path = pathlib.Path(path)
  fmt = detect_format(path) if fmt == "auto" else fmt
  pngs: list[pathlib.Path] = []
  if fmt == "store":
    ds = store.open_dataset(path, check=check)
    entries = ds.episodes
    skipped = [(f"shard {n}", r) for n, r in ds.report.skipped]
    skipped += [(f"orphan {n}", "not in the index") for n in ds.report.orphans]
    notes: list[str] = []
    title = f"{path} (store, check={check}): {len(ds.shards)}/{ds.report.n_shards} shards usable"
    if frames and out:
      plan = frame_plan([e.length for e in entries if e.has_rgb], frames)
      with_rgb = [e for e in entries if e.has_rgb]
      picked = sorted({e for e, _ in plan})
      eps = [(with_rgb[e].id, ds.read(with_rgb[e])) for e in picked]
      pngs = write_frames(eps, frames, pathlib.Path(out))
  else:
    stream = _adapter_stream(fmt, path, calib, mapping)
    eps = []
    entries = []
    for i, ep in enumerate(stream):
      entries.append(store.episode_entry(ep, shard=fmt, key=f"{i:05d}"))
      if frames and out and len(eps) < frames and ep.rgb is not None:
        eps.append((f"{fmt}_{i:05d}", ep))
    rep = stream.skipped
    skipped = [(f"{k} {n}", r) for k, n, r in rep.skipped]
    notes = list(rep.notes) + [f"masked view {c} of {e}: {r}" for e, c, r in rep.masked]
    title = f"{path} ({fmt} adapter): {rep.n_files} input files"
    if frames and out:
      pngs = write_frames(eps, frames, pathlib.Path(out))
  s = summarize(entries)
  text = format_summary(title, s, skipped, notes)
  if pngs:
    text += f"\nwrote {len(pngs)} frames to {out}"
  elif frames and out:
    text += "\nno frames written: no episode has images"
  return dict(s, format=fmt, skipped=[list(x) for x in skipped], notes=notes, text=text,
              pngs=[str(p) for p in pngs])


def main(argv: Optional[Iterable[str]] = None) -> int:
  ap = argparse.ArgumentParser(prog="python -m ucag_jax.data.inspect", description=__doc__.split("\n")[0])
  ap.add_argument("path")
  ap.add_argument("--format", default="auto", choices=("auto", "store", "robomimic", "lerobot", "egodex"))
  ap.add_argument("--calib", default=None, help="camera calibration JSON for an adapter")
  ap.add_argument("--mapping", default=None, help="LeRobot mapping JSON")
  ap.add_argument("--check", default="hash", choices=("size", "hash", "full"), help="store shard checks")
  ap.add_argument("--frames", type=int, default=0, help="number of PNG frames to write (with --out)")
  ap.add_argument("--out", default=None, help="folder for the PNG frames")
  ap.add_argument("--json", action="store_true", help="print the summary as JSON")
  args = ap.parse_args(None if argv is None else list(argv))
  if args.frames and not args.out:
    ap.error("--frames needs --out DIR")
  res = inspect_path(args.path, args.format, args.calib, args.mapping, args.check, args.frames, args.out)
  if args.json:
    print(json.dumps({k: v for k, v in res.items() if k != "text"}, indent=1))
  else:
    print(res["text"])
  return 0


if __name__ == "__main__":
  sys.exit(main())
