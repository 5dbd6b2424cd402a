"""Evaluation reports: Wilson intervals, markdown tables (paper Tables 3-4 layout), a bar plot, videos.

``write_report(out_dir, rows, meta)`` writes ``report.md`` (one table per
suite: rows tasks, columns success %, episodes, 95 % Wilson interval; the
perturbation suite gets a per-family table too), ``success.png`` and
whatever videos :func:`write_video` wrote there before.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time

import numpy as np

Z95 = 1.959963984540054


def wilson(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
  """The Wilson score interval ``(lo, hi)`` in [0, 1] of ``successes`` out of ``n`` (``(0, 1)`` if n = 0)."""
  if n <= 0:
    return 0.0, 1.0
  p = successes / n
  den = 1.0 + z * z / n
  centre = (p + z * z / (2 * n)) / den
  half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
  # At 0 or n successes the near end is exactly the rate (centre - half rounds to a few 1e-17).
  lo = 0.0 if successes <= 0 else max(0.0, centre - half)
  hi = 1.0 if successes >= n else min(1.0, centre + half)
  return lo, hi


@dataclasses.dataclass
class Row:
  """One evaluated suite item."""

  suite: str
  embodiment: str
  task: str
  family: str
  successes: int
  episodes: int
  final_successes: int = 0
  seconds: float = 0.0

  @property
  def rate(self) -> float:
    return self.successes / max(self.episodes, 1)


def _fmt(successes: int, n: int) -> tuple[str, str, str]:
  lo, hi = wilson(successes, n)
  return f"{100 * successes / max(n, 1):.1f}", str(n), f"[{100 * lo:.1f}, {100 * hi:.1f}]"


def table(rows, key, title: str) -> str:
  """Markdown table grouping ``rows`` by ``key(row)``, with an average row."""
  groups: dict[str, list[Row]] = {}
  for r in rows:
    groups.setdefault(key(r), []).append(r)
  lines = [f"### {title}", "", f"| {'task' if title else ''} | success % | episodes | 95 % Wilson CI |",
           "|---|---:|---:|---|"]
  for name, rs in groups.items():
    s, n = sum(r.successes for r in rs), sum(r.episodes for r in rs)
    lines.append("| " + " | ".join((name,) + _fmt(s, n)) + " |")
  s, n = sum(r.successes for r in rows), sum(r.episodes for r in rows)
  lines.append("| **average** | " + " | ".join(_fmt(s, n)) + " |")
  return "\n".join(lines) + "\n"


def markdown(rows, meta: dict) -> str:
  out = ["# Closed-loop evaluation", ""]
  for k, v in meta.items():
    out.append(f"- {k}: {v}")
  out += ["", "Success = the task check held at any control step (ever); 95 % Wilson score intervals.", ""]
  suites = list(dict.fromkeys(r.suite for r in rows))
  for s in suites:
    rs = [r for r in rows if r.suite == s]
    if s == "perturb":
      out.append(table(rs, lambda r: r.family, "perturb: per family (rows: families)"))
      out.append(table(rs, lambda r: f"{r.family} / {r.task}", "perturb: per family and task"))
    else:
      out.append(table(rs, lambda r: f"{r.embodiment}/{r.task}", s))
  return "\n".join(out)


def bar_plot(rows, path: str) -> str:
  """Bar plot of success per item with Wilson error bars (matplotlib, Agg)."""
  import matplotlib  # noqa: PLC0415
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt  # noqa: PLC0415
  labels = [f"{r.suite}:{r.task}" + ("" if r.family == "none" else f"+{r.family}") for r in rows]
  rate = np.array([100 * r.rate for r in rows])
  ci = np.array([wilson(r.successes, r.episodes) for r in rows]).reshape(-1, 2) * 100
  # Clipped at 0: at 0 % or 100 % the interval's near end equals the rate up to rounding.
  err = np.clip(np.stack([rate - ci[:, 0], ci[:, 1] - rate]), 0.0, None) if len(rows) else None
  fig, ax = plt.subplots(figsize=(max(6, 0.35 * len(rows) + 2), 4))
  ax.bar(np.arange(len(rows)), rate, yerr=err, capsize=2, color="#4c72b0")
  ax.set_xticks(np.arange(len(rows)), labels, rotation=75, ha="right", fontsize=7)
  ax.set_ylabel("success %")
  ax.set_ylim(0, 100)
  fig.tight_layout()
  fig.savefig(path, dpi=120)
  plt.close(fig)
  return path


def write_video(path: str, video: dict, b: int, fps: float, arm_valid, caption: str = "") -> str:
  """mp4 of episode ``b`` of a rollout's recorded ``video`` with p0/p1 drawn (every view)."""
  import jax.numpy as jnp  # noqa: PLC0415
  from ucag_jax.sim import view as view_lib  # noqa: PLC0415

  class _O:  # compose_frame reads obs.K / obs.T_world_cam / obs.rgb with a batch axis
    pass

  T, K = video["rgb"].shape[1:3]
  S = video["rgb"].shape[3]
  scale = max(1, math.ceil(256 / S))
  frames = []
  for t in range(T):
    o = _O()
    o.rgb, o.K, o.T_world_cam = (video[k][b:b + 1, t] for k in ("rgb", "K", "T_world_cam"))
    frames.append(view_lib.compose_frame(o, jnp.asarray(video["p0"][b:b + 1, t]), jnp.asarray(video["p1"][b:b + 1, t]),
                                         0, list(range(K)), np.asarray(arm_valid), scale,
                                         [f"{caption} t={t}"] * K))
  view_lib.write_mp4(path, np.stack(frames), fps=fps)
  return path


def stamp() -> str:
  return time.strftime("%Y%m%d-%H%M%S")


def write_rows(out_dir: str, rows, meta: dict) -> str:
  """``rows.json``: the rows and the run's settings, machine-readable (rewritten after every item, so an
  interrupted run keeps what it finished; :func:`read_rows` / ``--merge`` read it back)."""
  os.makedirs(out_dir, exist_ok=True)
  path = os.path.join(out_dir, "rows.json")
  tmp = path + ".tmp"
  with open(tmp, "w") as f:
    json.dump({"meta": meta, "rows": [dataclasses.asdict(r) for r in rows]}, f, indent=1)
  os.replace(tmp, path)
  return path


def read_rows(out_dir: str) -> tuple[list[Row], dict]:
  """The rows and settings of a run directory's ``rows.json``; a clear error if it is missing or broken."""
  path = os.path.join(out_dir, "rows.json")
  try:
    with open(path) as f:
      data = json.load(f)
    return [Row(**r) for r in data["rows"]], dict(data.get("meta", {}))
  except FileNotFoundError:
    raise FileNotFoundError(f"{path} does not exist: {out_dir} is not an evaluation run directory") from None
  except (json.JSONDecodeError, KeyError, TypeError) as e:
    raise ValueError(f"{path} is not a valid rows file ({e}); rerun that evaluation") from None


def write_report(out_dir: str, rows, meta: dict) -> str:
  """``report.md``, ``rows.json`` and ``success.png`` under ``out_dir``; returns the report path."""
  os.makedirs(out_dir, exist_ok=True)
  write_rows(out_dir, rows, meta)
  if rows:
    bar_plot(rows, os.path.join(out_dir, "success.png"))
  md = markdown(rows, meta)
  vids = sorted(f for f in os.listdir(out_dir) if f.endswith(".mp4"))
  if rows:
    md += "\n![success per task](success.png)\n"
  if vids:
    md += "\n## Videos\n\n" + "\n".join(f"- [{v}]({v})" for v in vids) + "\n"
  path = os.path.join(out_dir, "report.md")
  with open(path, "w") as f:
    f.write(md)
  return path
