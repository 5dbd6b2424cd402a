"""Several tasks of one scene behind one task interface: the task is per-episode data (``lax.switch``).

A :class:`TaskSwitch` holds the tasks an embodiment's scene runs; an
episode's :class:`TaskSwitchParams` carries its task's index beside the
usual layout and choices, and ``sample`` / ``success`` dispatch on it with
``jax.lax.switch``. An :class:`~ucag_jax.sim.envs.Env` built on a switch
compiles its reset and step once for all of its tasks, so a whole suite of
one robot runs as one batch (:mod:`ucag_jax.eval.batch`).

Every task of a switch must share the params' structure (the tasks of one
family do: ``object_qpos (O, 7)`` of every scene object and ``choice (C,)``),
so the branches of the switch return the same shapes; under ``vmap`` every
branch runs and the episode's own is selected, which leaves its values those
of the task on its own.

>>> from ucag_jax.sim import tasks
>>> sw = tasks.TaskSwitch.of(["pick_cube", "stack_cubes"])
>>> p = sw.sample(jax.random.PRNGKey(0), task_id=1)       # doctest: +SKIP
>>> int(p.task_id), p.object_qpos.shape                    # doctest: +SKIP
(1, (5, 7))

Shapes: O objects of the scene, C = :data:`~.base.MAX_CHOICES` choice slots.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import jax
import jax.numpy as jnp

from ucag_jax import _pytree
from ucag_jax.sim.tasks import base


@_pytree.dataclass
class TaskSwitchParams:
  """One episode's layout, choices and task (a pytree; a leading B when batched).

  Attributes:
    object_qpos: ``(O, 7)`` as in :class:`~.base.TaskParams`.
    choice: ``(C,)`` int32 as in :class:`~.base.TaskParams`.
    task_id: ``()`` int32 index into :attr:`TaskSwitch.tasks`.
  """

  object_qpos: jax.Array
  choice: jax.Array
  task_id: jax.Array

  def inner(self) -> base.TaskParams:
    """The :class:`~.base.TaskParams` the episode's own task sees."""
    return base.TaskParams(object_qpos=self.object_qpos, choice=self.choice)


@dataclasses.dataclass(frozen=True)
class TaskSwitch:
  """The tasks of one family with the task chosen per episode (module docstring).

  Attributes:
    tasks: the tasks, in index order (``task_id`` i is ``tasks[i]``).
  """

  tasks: tuple[base.Task, ...]

  def __post_init__(self):
    if not self.tasks:
      raise ValueError("a TaskSwitch needs at least one task")
    fams = sorted({t.family for t in self.tasks})
    if len(fams) != 1:
      raise ValueError(f"a TaskSwitch's tasks must share one task family (one scene), got families {fams}; "
                       "build one switch per embodiment (tasks.tasks_for(embodiment))")
    names = [t.name for t in self.tasks]
    if len(set(names)) != len(names):
      raise ValueError(f"a TaskSwitch's task names must be distinct, got {names}")

  @staticmethod
  def of(tasks: Sequence[base.Task | str]) -> "TaskSwitch":
    """A switch over tasks or registered task names (unknown names raise ``KeyError`` listing the known)."""
    return TaskSwitch(tuple(base.get_task(t) if isinstance(t, str) else t for t in tasks))

  @property
  def family(self) -> str:
    return self.tasks[0].family

  @property
  def name(self) -> str:
    return "switch(" + ",".join(t.name for t in self.tasks) + ")"

  @property
  def names(self) -> tuple[str, ...]:
    return tuple(t.name for t in self.tasks)

  def index(self, name: str) -> int:
    """The ``task_id`` of the task called ``name``; a ``ValueError`` naming the switch's tasks otherwise."""
    try:
      return self.names.index(name)
    except ValueError:
      raise ValueError(f"task {name!r} is not one of this switch's tasks {self.names}; build the switch "
                       "(or the suite env) over the tasks you evaluate") from None

  def sample(self, key: jax.Array, scene=None, task_id: jax.Array | int = 0) -> TaskSwitchParams:
    """Task ``task_id``'s ``sample(key, scene)`` with the index attached (jittable, vmappable).

    Args:
      key: PRNG key; scene: as :meth:`Task.sample <.base.Task.sample>`.
      task_id: ``()`` int index into :attr:`tasks` (may be traced; clamped by ``lax.switch``).
    """
    tid = jnp.asarray(task_id, jnp.int32)
    p = jax.lax.switch(tid, [lambda k, t=t: t.sample(k, scene) for t in self.tasks], key)
    return TaskSwitchParams(object_qpos=p.object_qpos, choice=p.choice, task_id=tid)

  def success(self, scene, params: TaskSwitchParams, qpos: jax.Array, qvel: jax.Array | None = None) -> jax.Array:
    """``()`` bool: the episode's own task's :meth:`Task.success <.base.Task.success>` (jittable)."""
    inner = params.inner()
    fns = [lambda q, v, t=t: jnp.asarray(t.success(scene, inner, q, v), bool) for t in self.tasks]
    return jax.lax.switch(jnp.asarray(params.task_id, jnp.int32), fns, qpos, qvel)

  def instruction(self, params: TaskSwitchParams, paraphrase_idx: int = 0, heldout: bool = False) -> str:
    """The episode's own task's instruction (host side, one episode)."""
    return self.tasks[int(params.task_id)].instruction(params.inner(), paraphrase_idx, heldout)

  def instructions(self, params: TaskSwitchParams, heldout: bool = False) -> tuple[str, ...]:
    return self.tasks[int(params.task_id)].instructions(params.inner(), heldout)
