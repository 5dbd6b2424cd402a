"""Fixed-seed evaluation suites (DESIGN.md §8; paper Tables 3-4).

A :class:`Suite` is a tuple of :class:`SuiteItem` s, each one (embodiment,
task, optional perturbation) with a fixed list of episode seeds. Items are
backend-agnostic: the same item runs on ``"c"`` or ``"mjx"`` (the backend is a
rollout argument, never part of the suite).

=============  ===========================================================
suite          items
=============  ===========================================================
single_arm     panda × its demonstrated tasks
bimanual       aloha × the bimanual tasks
humanoid       gr1 × the humanoid tasks
perturb        the 7 perturbation families, one at a time, on single_arm
               at level :data:`PERTURB_LEVEL` (severity 0.5)
arx_zero_shot  arx × the bimanual tasks (no ARX demonstrations)
human_only     pick_bread on panda (demonstrated by the human hand only)
=============  ===========================================================

Episodes: :data:`FULL_EPISODES` per item (``full=True``), else
:data:`QUICK_EPISODES`. Seeds of an item are ``base_seed + i`` with
``base_seed`` fixed per suite, so the quick set is a prefix of the full one.
"""

from __future__ import annotations

import dataclasses
import zlib

from ucag_jax.sim import perturb as perturb_lib
from ucag_jax.sim import tasks as tasks_lib

FULL_EPISODES = 50
QUICK_EPISODES = 2
#: LIBERO-Plus-style level of the perturbation suite (severity = level / 4).
PERTURB_LEVEL = 2


@dataclasses.dataclass(frozen=True)
class SuiteItem:
  """One (embodiment, task[, perturbation]) cell of a suite.

  Attributes:
    embodiment: registry name.
    task: task name (:func:`ucag_jax.sim.tasks.get_task`).
    perturbation: one family at one severity, or None. Its ``seed`` is a
      base: episode ``i`` uses ``seed + seeds[i]`` (different draws per episode).
    base_seed: episode ``i`` of the item is seeded ``base_seed + i``.
  """

  embodiment: str
  task: str
  perturbation: perturb_lib.Perturbation | None = None
  base_seed: int = 0

  @property
  def family(self) -> str:
    """The perturbation family, or ``"none"``."""
    return "none" if self.perturbation is None else self.perturbation.family

  @property
  def name(self) -> str:
    p = "" if self.perturbation is None else f"+{self.perturbation.family}@{self.perturbation.severity:g}"
    return f"{self.embodiment}/{self.task}{p}"

  def seeds(self, n: int) -> tuple[int, ...]:
    """The first ``n`` episode seeds."""
    return tuple(self.base_seed + i for i in range(int(n)))


@dataclasses.dataclass(frozen=True)
class Suite:
  """A named, fixed set of items. ``episodes(full)`` is the per-item count."""

  name: str
  items: tuple[SuiteItem, ...]
  description: str = ""

  def episodes(self, full: bool = False, override: int | None = None) -> int:
    if override is not None:
      if int(override) < 1:
        raise ValueError(f"episodes must be >= 1, got {override}")
      return int(override)
    return FULL_EPISODES if full else QUICK_EPISODES


def _seed(name: str) -> int:
  """A fixed base seed per suite name (stable across Python runs)."""
  return (zlib.crc32(name.encode()) % 10_000) * 1_000


def _items(embodiment: str, task_names, suite: str, perturbation=None) -> tuple[SuiteItem, ...]:
  return tuple(SuiteItem(embodiment, t, perturbation, _seed(suite)) for t in task_names)


def _build() -> dict[str, Suite]:
  sa = [t.name for t in tasks_lib.demo_tasks_for("panda")]
  bi = [t.name for t in tasks_lib.tasks_for("aloha")]
  hu = [t.name for t in tasks_lib.tasks_for("gr1")]
  perturbed = []
  for fam in perturb_lib.FAMILIES:
    p = perturb_lib.Perturbation.from_level(fam, PERTURB_LEVEL, seed=_seed("perturb/" + fam))
    # Same episode seeds as single_arm: perturbed vs clean on identical layouts.
    perturbed += _items("panda", sa, "single_arm", p)
  return {
      "single_arm": Suite("single_arm", _items("panda", sa, "single_arm"), "panda x its demonstrated tasks"),
      "bimanual": Suite("bimanual", _items("aloha", bi, "bimanual"), "aloha x bimanual tasks"),
      "humanoid": Suite("humanoid", _items("gr1", hu, "humanoid"), "gr1 x humanoid tasks"),
      "perturb": Suite("perturb", tuple(perturbed),
                       f"7 families one at a time on single_arm, level {PERTURB_LEVEL} "
                       f"(severity {PERTURB_LEVEL / (perturb_lib.N_LEVELS - 1):g})"),
      "arx_zero_shot": Suite("arx_zero_shot", _items("arx", bi, "bimanual"), "arx x bimanual tasks, zero-shot"),
      "human_only": Suite("human_only", _items("panda", ["pick_bread"], "human_only"),
                          "pick_bread on panda (human-hand demonstrations only)"),
  }


SUITES: dict[str, Suite] = _build()


def for_embodiment(embodiment: str) -> Suite:
  """A suite of one registered embodiment (one registered at run time too) × every task its scene runs."""
  name = f"{embodiment}_tasks"
  return Suite(name, _items(embodiment, [t.name for t in tasks_lib.tasks_for(embodiment)], name),
               f"{embodiment} x its family's tasks")


def get_suite(name: str) -> Suite:
  """The suite called ``name``; unknown names raise ``KeyError`` listing the known ones."""
  try:
    return SUITES[name]
  except KeyError:
    raise KeyError(f"unknown suite {name!r}; known: {', '.join(SUITES)} (or 'all')") from None


def resolve(name: str) -> tuple[Suite, ...]:
  """``"all"`` → every suite; a comma-separated list → those suites."""
  if name == "all":
    return tuple(SUITES.values())
  return tuple(get_suite(n.strip()) for n in name.split(",") if n.strip())
