"""The one registry of expert plans: a :class:`PlanSpec` per (task, embodiment family).

A spec says everything the batched expert needs about a plan: the plan
function, its tuned constants (a frozen dataclass, :attr:`PlanSpec.tuning`),
the phases at which it is planned again and the phase from which a settled
success may end the episode — phases by **name** (``Script.phase_names``),
never by position:

>>> @register("pick_cube", families=("single_arm",), tuning=PandaTuning())
... def plan_pick_cube(scene, task, params, p1_world, R_world, qpos, tuning):
...   ...  # -> script.Script

The plan signature is fixed::

    plan_fn(scene, task, params, p1_world (2, 3), R_world (2, 3, 3), qpos (nq,), tuning) -> Script

one environment, pure jnp in the arrays (it is vmapped over environments);
``params`` is that environment's :class:`~ucag_jax.sim.tasks.TaskParams`,
``p1_world`` / ``R_world`` its anchors and manipulator frames at the start
(``Obs``), ``qpos`` its model positions (object poses), ``tuning`` the
spec's tuned constants (or a variant of them made with
``dataclasses.replace``: a sweep). The number of phases, their lengths and
names are static per task (Python values).

The built-in plans (:mod:`ucag_jax.experts.plans`) are imported on the first
lookup.
"""

from __future__ import annotations

import dataclasses
import importlib
from typing import Any, Callable, Sequence

from ucag_jax import embodiments

PlanFn = Callable[..., Any]  # -> ucag_jax.experts.script.Script

#: Modules whose import registers the built-in plans (loaded on first lookup).
_BUILTIN_PLAN_MODULES = ("ucag_jax.experts.plans.single_arm", "ucag_jax.experts.plans.human_hand",
                         "ucag_jax.experts.plans.bimanual", "ucag_jax.experts.plans.humanoid",
                         "ucag_jax.experts.plans.handover")


@dataclasses.dataclass(frozen=True)
class PlanSpec:
  """An expert plan and what the batched expert needs to know about it.

  Attributes:
    task: the task name (:func:`ucag_jax.sim.tasks.names`).
    family: the embodiment family it is for.
    plan: the plan function (module docstring).
    tuning: its tuned constants (a frozen dataclass; None: it has none).
    replan_phases: names of the phases (in the order they come) at whose
      start the plan is called again with the start anchors and the object
      poses of that moment; its phases from there on replace the old ones
      (what has happened stays; see :meth:`ucag_jax.experts.Expert.replan`).
      For a stage that depends on where an earlier one left an object.
    end_phase: name of the first phase in which a success that has held for
      ``settle_steps`` ends the episode (:mod:`ucag_jax.experts`, "Episode
      end"); for a plan whose later phases are a second attempt, run only by
      episodes the first one did not finish. None: the last phase.
  """

  task: str
  family: str
  plan: PlanFn
  tuning: Any = None
  replan_phases: tuple[str, ...] = ()
  end_phase: str | None = None


_SPECS: dict[tuple[str, str], PlanSpec] = {}


def _families(families: str | Sequence[str]) -> tuple[str, ...]:
  fams = (families,) if isinstance(families, str) else tuple(families)
  if not fams:
    raise ValueError("register: give at least one embodiment family")
  for f in fams:
    if f not in embodiments.FAMILIES:
      raise ValueError(f"unknown embodiment family {f!r}; expected one of {embodiments.FAMILIES}")
  return fams


def _phase_names(replan_phases) -> tuple[str, ...]:
  """``register``'s ``replan_phases`` as a tuple of distinct names (empty: none)."""
  if replan_phases is None:
    return ()
  names = (replan_phases,) if isinstance(replan_phases, str) else tuple(replan_phases)
  if not names:
    raise ValueError("replan_phases: give None or at least one phase name")
  if not all(isinstance(n, str) and n for n in names):
    raise ValueError(f"replan_phases: phases are named by non-empty strings, got {replan_phases!r}")
  if len(set(names)) != len(names):
    raise ValueError(f"replan_phases: phases repeat in {replan_phases!r}")
  return names


def register(task_name: str, families: str | Sequence[str], *, tuning: Any = None,
             replan_phases: str | Sequence[str] | None = None,
             end_phase: str | None = None) -> Callable[[PlanFn], PlanFn]:
  """Decorator: ``plan_fn`` is the expert plan of ``task_name`` on these embodiment families.

  Args:
    task_name: a name from :func:`ucag_jax.sim.tasks.names`.
    families: one family or several (``"single_arm"``, ``"bimanual"``,
      ``"humanoid"``, ``"human_hand"``); registering a (task, family) pair
      twice with different plans raises.
    tuning, replan_phases, end_phase: see :class:`PlanSpec` (phase names).
  """
  from ucag_jax.sim import tasks  # noqa: PLC0415
  tasks.get_task(task_name)  # raises for unknown tasks, listing the known ones
  fams = _families(families)
  replan = _phase_names(replan_phases)
  if end_phase is not None and not (isinstance(end_phase, str) and end_phase):
    raise ValueError(f"end_phase must be a phase name, got {end_phase!r}")
  if tuning is not None and not (dataclasses.is_dataclass(tuning) and type(tuning).__dataclass_params__.frozen):
    raise TypeError(f"tuning must be a frozen dataclass instance, got {type(tuning).__name__}")

  def deco(fn: PlanFn) -> PlanFn:
    for f in fams:
      old = _SPECS.get((task_name, f))
      if old is not None and old.plan is not fn:
        raise ValueError(f"an expert plan for task {task_name!r} on family {f!r} is already registered "
                         f"({old.plan.__module__}.{old.plan.__name__})")
      _SPECS[(task_name, f)] = PlanSpec(task=task_name, family=f, plan=fn, tuning=tuning,
                                        replan_phases=replan, end_phase=end_phase)
    return fn

  return deco


def _load_builtin_plans() -> None:
  """Import the modules that register the built-in plans (once)."""
  for mod in _BUILTIN_PLAN_MODULES:
    importlib.import_module(mod)


def registered() -> tuple[tuple[str, str], ...]:
  """Every registered ``(task_name, family)`` pair, sorted."""
  _load_builtin_plans()
  return tuple(sorted(_SPECS))


def get(task_name: str, embodiment: str) -> PlanSpec:
  """The plan spec of ``task_name`` for ``embodiment`` (a registry name; its family picks the plan).

  Raises:
    KeyError: no plan for that task and family (the message lists what exists).
  """
  _load_builtin_plans()
  family = embodiments.get(embodiment).family
  try:
    return _SPECS[(task_name, family)]
  except KeyError:
    have = sorted(t for t, f in _SPECS if f == family)
    raise KeyError(f"no expert plan for task {task_name!r} on {embodiment!r} (family {family!r}); "
                   f"plans for that family: {have}") from None


def has_plan(task_name: str, embodiment: str) -> bool:
  """Whether :func:`get` finds a plan."""
  try:
    get(task_name, embodiment)
  except KeyError:
    return False
  return True
