"""Language-conditioned tabletop tasks: randomised layouts and state-based success checks.

A :class:`Task` samples a layout (initial free-joint poses of every object of
the scene plus the task's integer choices: which cube, which side, ...) with
a pure, jittable ``sample(key, scene)``; renders an instruction on the host;
and checks success from the state with a jittable ``success(scene, params,
qpos)`` that accepts MJX ``data.qpos`` and C MuJoCo's NumPy ``qpos`` alike.

>>> import jax
>>> from ucag_jax.sim import scenes, tasks
>>> task = tasks.get_task("stack_cubes")
>>> params = jax.vmap(task.sample)(jax.random.split(jax.random.key(0), 8))  # 8 layouts
>>> params.object_qpos.shape, params.choice.shape
((8, 5, 7), (8, 2))
>>> p = jax.tree.map(lambda x: x[0], params)
>>> task.instruction(p)  # doctest: +SKIP
'stack the green cube on the red cube'
>>> scene = scenes.get_scene("panda")
>>> bool(task.success(scene, p, task.reset_qpos(scene, p)))
False
>>> bool(task.success(scene, p, tasks.place_success_state(task, p, scene)))
True

Scenes of one family share their world-frame layout (panda and human_hand;
aloha and arx), so params sampled once are valid in every scene of the
family; ``sample(key)`` without a scene uses the family's reference scene
(``Family.reference_embodiment``).

Modules: :mod:`.base` (``TaskParams``, ``Task``, the registry), :mod:`.sampling`
(layout sampling), :mod:`.switch` (several tasks as one, the task per
episode: :class:`TaskSwitch`), :mod:`.predicates` (state predicates and thresholds),
:mod:`.success_states` (solved-state builders), and one module per task family
holding its tasks and their paraphrases: :mod:`.single_arm`, :mod:`.bimanual`,
:mod:`.humanoid`. A new task is a :class:`Task` subclass passed to
:func:`register`.

Tasks per family (``tasks_for``):

* single arm (panda) and human hand: ``pick_cube``, ``place_cube_on_plate``,
  ``push_cube``, ``stack_cubes``, and ``pick_bread`` (demonstrated only by
  the human hand, evaluated on robots: :attr:`Task.demo_embodiments`);
* bimanual (aloha, arx): ``handover_block``, ``lift_tray``,
  ``place_cube_side_plate``, ``cubes_in_box``;
* humanoid (gr1): ``tray_to_plate``, ``lift_object``, ``object_in_box``,
  ``handover_object``.

Sides are the robot's (the human's) own: "left" is +y for the single arm,
the human hand and the humanoid, and the -x arm of the bimanual rig.

Success thresholds (:mod:`.predicates`): lifted = the object's centre at least :data:`LIFT_M`
above its resting height on the table; held by a manipulator = lifted and
within :data:`HOLD_DIST_M` of that manipulator's grasp point (p1; for the
human hand the thumb-index midpoint); released by the other = farther than
:data:`RELEASE_DIST_M`; on a plate / cube / tray = centre inside its inner
footprint at resting height (:data:`REST_TOL_M`); in the box = centre inside
the walls, bottom between the floor and the rim; resting = speed below :data:`REST_SPEED_M_S` (checked
only when ``qvel`` is given).

Shapes: O objects of the scene, C = :data:`MAX_CHOICES` choice slots.
"""

from __future__ import annotations

from ucag_jax.sim.tasks.base import (
    MAX_CHOICES,
    OTHER_SIDE,
    SIDES,
    Task,
    TaskParams,
    demo_tasks_for,
    get_task,
    names,
    place_success_state,
    register,
    tasks_for,
)
from ucag_jax.sim.tasks.predicates import (
    HANDLE_DIST_M,
    HOLD_DIST_M,
    LEVEL_COS,
    LIFT_M,
    RELEASE_DIST_M,
    REST_SPEED_M_S,
    REST_TOL_M,
)
from ucag_jax.sim.tasks.sampling import MARGIN_M, N_CANDIDATES, sample_layout
from ucag_jax.sim.tasks.success_states import LIFTED_STATE_M
from ucag_jax.sim.tasks.switch import TaskSwitch, TaskSwitchParams
# The family modules register their tasks on import, in this order.
from ucag_jax.sim.tasks import single_arm
from ucag_jax.sim.tasks import bimanual
from ucag_jax.sim.tasks import humanoid
from ucag_jax.sim.tasks.single_arm import PickBread, PickCube, PlaceCubeOnPlate, PushCube, StackCubes
from ucag_jax.sim.tasks.bimanual import CubesInBox, HandoverBlock, LiftTray, PlaceCubeSidePlate
from ucag_jax.sim.tasks.humanoid import HandoverObject, LiftObject, ObjectInBox, TrayToPlate
