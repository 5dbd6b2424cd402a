"""The task interface: :class:`TaskParams`, :class:`Task`, and the registry of tasks.

A task is registered with :func:`register` (the family modules do, on
import); :func:`tasks_for` gives the tasks an embodiment's scene runs (those of
its ``Family.task_family``).
"""

from __future__ import annotations

import abc
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax import _pytree
from ucag_jax import embodiments
from ucag_jax import families
from ucag_jax.sim import scenes as scenes_lib
from ucag_jax.sim.tasks import predicates

MAX_CHOICES = 2
SIDES = ("left", "right")
OTHER_SIDE = {"left": "right", "right": "left"}


@_pytree.dataclass
class TaskParams:
  """One episode's layout and choices (a pytree: ``jax.vmap(task.sample)`` batches it).

  Attributes:
    object_qpos: ``(O, 7)`` initial free-joint qpos of every scene object
      (position xyz in m, then quaternion wxyz), in ``scene.objects`` order.
    choice: ``(C,)`` int32 task choices (meaning per task, e.g. ``[cube,
      plate]``); unused slots are 0.
  """

  object_qpos: jax.Array
  choice: jax.Array



def scene_static(scene, family: str) -> scenes_lib.SceneStatic:
  """The :class:`~ucag_jax.sim.scenes.SceneStatic` of ``scene`` (a Scene or its static), or of the
  task family's reference scene when ``scene`` is None."""
  if scene is None:
    return scenes_lib.get_scene(families.get(family).reference_embodiment).static
  if isinstance(scene, scenes_lib.Scene):
    return scene.static
  return scene


def colour(obj: str) -> str:
  """The colour word of an object named ``<kind>_<colour>``."""
  return obj.split("_", 1)[1]


@dataclasses.dataclass(frozen=True)
class Task(abc.ABC):
  """A language-conditioned task (pure data plus methods; shared by the scenes of a family).

  Attributes:
    name: registry key.
    family: task family: ``"single_arm"`` (panda and human hand),
      ``"bimanual"`` or ``"humanoid"``.
    template: the canonical instruction, e.g. ``"pick up the {colour} cube"``.
    paraphrases: training instructions (the template first), ``str.format``
      templates over the words of :meth:`words`.
    heldout_paraphrases: instructions kept out of training (language perturbation).
    demo_embodiments: embodiments whose demonstrations of this task exist
      in training data; any embodiment of the family may be evaluated on it.
  """

  name: str
  family: str
  template: str
  paraphrases: tuple[str, ...]
  heldout_paraphrases: tuple[str, ...]
  demo_embodiments: tuple[str, ...]

  # -- to override ----------------------------------------------------------------------------------------
  def _choice(self, key: jax.Array) -> jax.Array:
    """``(C,)`` int32 choices."""
    return jnp.zeros((MAX_CHOICES,), jnp.int32)

  @abc.abstractmethod
  def _layout(self, key: jax.Array, st: scenes_lib.SceneStatic, choice: jax.Array) -> jax.Array:
    """``(O, 7)`` initial object qpos for these choices (jittable)."""

  def words(self, choice: np.ndarray) -> dict[str, str]:
    """Words filling the instruction templates for these choices."""
    return {}

  def nouns(self) -> tuple[str, ...]:
    """Nouns every instruction of this task contains."""
    return ()

  def named_objects(self, choice: np.ndarray) -> tuple[str, ...]:
    """Scene objects the instruction names for these choices, the one acted on first (the
    grounding target: where the policy must look). Host side."""
    return ()

  @abc.abstractmethod
  def _success(self, s: predicates.State, choice: jax.Array) -> jax.Array:
    """``()`` bool success of the state ``s`` (jittable)."""

  @abc.abstractmethod
  def _success_state(self, scene: scenes_lib.Scene, qpos: np.ndarray, choice: np.ndarray) -> np.ndarray:
    """A ``qpos`` in which the task is solved (host side; for tests)."""

  # -- public ---------------------------------------------------------------------------------------------------
  @property
  def reference_embodiment(self) -> str:
    """The scene ``sample`` uses when none is given."""
    return families.get(self.family).reference_embodiment

  def sample(self, key: jax.Array, scene=None) -> TaskParams:
    """A random layout and choices (jittable, vmappable over ``key``).

    Args:
      key: PRNG key; the same key gives the same params.
      scene: a :class:`~ucag_jax.sim.scenes.Scene` or its ``static``; default
        the family's reference scene (layouts are shared within a family).
    """
    st = scene_static(scene, self.family)
    k_choice, k_layout = jax.random.split(key)
    choice = self._choice(k_choice)
    return TaskParams(object_qpos=self._layout(k_layout, st, choice), choice=choice)

  def instruction(self, params: TaskParams, paraphrase_idx: int = 0, heldout: bool = False) -> str:
    """The instruction text (host side); ``paraphrase_idx`` wraps around the set."""
    pool = self.heldout_paraphrases if heldout else self.paraphrases
    return pool[int(paraphrase_idx) % len(pool)].format(**self.words(np.asarray(params.choice)))

  def instructions(self, params: TaskParams, heldout: bool = False) -> tuple[str, ...]:
    """Every paraphrase of the set for these params."""
    pool = self.heldout_paraphrases if heldout else self.paraphrases
    return tuple(self.instruction(params, i, heldout) for i in range(len(pool)))

  def keywords(self, params: TaskParams) -> tuple[str, ...]:
    """Words every instruction for these params contains (object, colour, side)."""
    return tuple(self.words(np.asarray(params.choice)).values()) + self.nouns()

  def success(self, scene, params: TaskParams, qpos: jax.Array, qvel: jax.Array | None = None) -> jax.Array:
    """``()`` bool: is the task solved in this state? Jittable; vmap at the call site.

    Args:
      scene: :class:`~ucag_jax.sim.scenes.Scene` or its ``static`` pytree.
      params: this episode's :class:`TaskParams`.
      qpos: ``(nq,)`` model positions (MJX ``data.qpos`` or C ``MjData.qpos``).
      qvel: optional ``(nv,)``; when given, placed objects must also be at rest.
    """
    st = scene_static(scene, self.family)
    return jnp.asarray(self._success(predicates.State(st, qpos, qvel), jnp.asarray(params.choice)), bool)

  def reset_qpos(self, scene: scenes_lib.Scene, params: TaskParams) -> np.ndarray:
    """``(nq,)`` robot at home, objects at ``params.object_qpos`` (host side)."""
    return scene.with_objects(scene.home_qpos, np.asarray(params.object_qpos))


def place_success_state(task: Task, params: TaskParams, scene: scenes_lib.Scene) -> np.ndarray:
  """A ``qpos (nq,)`` in which ``task`` is solved, built from ``params``' layout (host side).

  Objects are put where the task wants them (on the plate, in the box, ...);
  for held objects the robot is moved by IK (C MuJoCo) when its home pose
  does not already hold the grasp point high enough, and the object is put
  at the grasp point. A kinematic state, not a physically settled one.
  """
  qpos = task.reset_qpos(scene, params)
  return task._success_state(scene, qpos, np.asarray(params.choice))


# ---- registry -------------------------------------------------------------------------------------------------

_TASKS: dict[str, Task] = {}


def register(task: Task, overwrite: bool = False) -> Task:
  """Add a task to the registry (its ``name`` the key); returns it.

  Raises:
    ValueError: for a name already taken (unless ``overwrite``) or an unknown task family.
  """
  families.get(task.family)
  if task.name in _TASKS and not overwrite:
    raise ValueError(f"task {task.name!r} is already registered; pass overwrite=True to replace it")
  _TASKS[task.name] = task
  return task


def names() -> tuple[str, ...]:
  """Every task name, in registration order."""
  return tuple(_TASKS)


def get_task(name: str) -> Task:
  """The task called ``name``; unknown names raise ``KeyError`` listing the known ones."""
  try:
    return _TASKS[name]
  except KeyError:
    raise KeyError(f"unknown task {name!r}; known: {', '.join(_TASKS)}") from None


def tasks_for(embodiment: str | embodiments.Embodiment) -> tuple[Task, ...]:
  """The tasks an embodiment's scene can run (evaluation included), in registration order."""
  emb = embodiments.get(embodiment) if isinstance(embodiment, str) else embodiment
  task_family = emb.family_record.task_family
  return tuple(t for t in _TASKS.values() if t.family == task_family)


def demo_tasks_for(embodiment: str | embodiments.Embodiment) -> tuple[Task, ...]:
  """The tasks an embodiment has demonstrations of (e.g. the bread pickup: human hand only)."""
  name = embodiment if isinstance(embodiment, str) else embodiment.name
  return tuple(t for t in tasks_for(embodiment) if name in t.demo_embodiments)
