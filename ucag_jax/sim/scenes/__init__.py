"""Tabletop scenes, one per embodiment, composed from the robot MJCFs with ``mujoco.MjSpec``.

Each scene is a floor plane, a table (box), the robot attached under the name
prefix ``"robot/"``, a few coloured free objects built from boxes and capsules
only (cubes, a bread loaf, plates, a tray, an open box), flat target regions
(visual only), one fixed third-person camera and, for the human hand, an
egocentric camera on a mocap body. :func:`build_all` writes the built-ins' to
``assets/scenes/<embodiment>_table.xml`` (open them in the MuJoCo viewer);
:func:`get_scene` loads from there, or composes in memory the scene of a robot
registered at run time with an ``embodiments.SceneSpec``.

Modules: :mod:`.objects` (the free objects), :mod:`.layouts` (the table of
each task family), :mod:`.compose` (MjSpec composition, physics options,
MJCF output), :mod:`.scene` (:class:`Scene`, :class:`SceneStatic`,
:func:`get_scene`). A robot's own place (base pose, home pose, views) is its
``SceneSpec``, registered with it (``ucag_jax/embodiments/builtin.py``).

>>> from ucag_jax.sim import scenes
>>> s = scenes.get_scene("panda")
>>> s.objects
('cube_red', 'cube_green', 'plate_blue', 'plate_yellow', 'bread')
>>> s.cameras
('front', 'robot/wrist_cam')

World frame: z up, the floor at z = 0, the table top at ``TABLE_TOP_Z``. Scenes
of one task family (``Family.task_family``) share the table, the objects and
their world-frame workspace (panda and human_hand; aloha and arx), so task
layouts transfer.

* single arm / human hand: the robot base (or the operator) at x = -0.45,
  facing +x; "left" is +y (the robot's left).
* bimanual: the rig origin (``robot/base``) at the table-top centre; +x from
  the left arm to the right arm; the operator side is -y.
* humanoid: the pelvis at x = -0.35, facing +x, at table-top height; left is +y.

Collisions (only the pairs tasks need; robot links never collide):

======================  =======  ===========  ===============================
geom                    contype  conaffinity  touches
======================  =======  ===========  ===============================
robot pads (robot MJCF)   2        1          table, objects (condim: the MJCF's)
table top                 1        0          pads, objects' solid geoms
floor                     0        0          nothing (8 / 0 with floor contacts)
object, solid             5        13         pads, table, objects
object, upper (walls)     5        4          pads, objects
visual (rims, regions)    0        0          nothing
======================  =======  ===========  ===============================

Pairs of "container" objects (plates, tray, box) are excluded from each other
(``<exclude>``): layouts keep them apart and no task stacks them.

Physics (chosen for stable friction grasps; C MuJoCo and MJX read the same
model). ``timestep`` 5 ms, ``implicitfast`` (joint damping implicit), Newton
solver, pyramidal friction cones with ``impratio`` 5 (stiffer tangential than
normal contact: a pinch grasp does not creep), condim 3 on objects and on the
pads of every robot but gr1 (4, torsional friction), friction 1.5 on pads and
1.0 on objects. Measured on the panda pinch-and-lift
(``tests/test_scenes.py``): pyramidal cones hold the cube for impratio 1-10 and
5 or 10 iterations (slip < 2 mm over a 15 cm lift); elliptic cones with
impratio >= 5 ejected it. Grasps are pure friction contacts: there are no welds
and nothing is teleported. Control runs at ``CONTROL_HZ`` = 20 Hz:
``N_SUBSTEPS`` = 10 physics steps per control step.

What each physics step costs is :data:`CONTACTS` (a :class:`ContactSettings`;
issue 19 made them cheaper, :data:`LEGACY_CONTACTS` keeps the settings before
it to compare against; ``experiments/results/bench_contacts_cpu.md``):

==================  ======  ===  ==================================================
setting             before  now  why
==================  ======  ===  ==================================================
iterations          10      8    MJX runs the Newton loop until every environment
                                 of the batch converges or hits this; at 4-6 the C
                                 panda push fails (5: 84 %, 6: 95 %, 8: 98 % of
                                 seeds 0-99, 98 % at 10)
ls_iterations       8       4    under ``vmap`` MJX runs every line-search
                                 iteration; 4 pushes as well as 8 (98 %)
pad condim          4       3    the robot MJCF's pad class (``None`` here): 3 for
                                 panda, aloha, arx, human_hand (pinch holds drift
                                 1-4 mm over 5 s either way; one condim group, so
                                 one MJX contact cap); gr1 keeps 4 (with 3 its
                                 tray_to_plate fell from 192 to 179 of 200)
floor contacts      on      off  tasks fail an object that leaves the table
                                 anyway; it falls through the floor
max_contact_points  64      48   MJX: contacts kept per condim group (deepest
                                 first; C MuJoCo ignores it): expert episodes of
                                 every scene touch at most 40 at once
max_geom_pairs      24      48   MJX: pairs kept per collision function (nearest
                                 first; C ignores it): with one condim group 24
                                 lost up to 16 touching contacts (aloha box)
==================  ======  ===  ==================================================

MJX reads the last two as the custom numerics ``max_contact_points`` and
``max_geom_pairs``. The settings are kept only if the grasp tests pass, every
expert's success over seeds 0-199 stays within 2 points (C backend) and the
MJX/C parity test (``tests/test_envs.py``) holds. Under ``vmap`` 1 iteration
gave NaN in an earlier probe.

Cameras: intrinsics follow :func:`ucag_jax.geometry.intrinsics_from_fovy`
(``f = 0.5 S / tan(fovy / 2)`` for an S x S image, principal point at the
centre); :data:`FRONT_FOVY_DEG`, :data:`EGO_FOVY_DEG`; the robots' own cameras
keep the fovy of their MJCF (panda wrist 70 deg, gr1 head 60 deg, aloha/arx
wrists 58 deg). The egocentric camera's frame IS its mocap body's frame
(MuJoCo camera convention: -z forward, +y up): set ``data.mocap_pos`` /
``data.mocap_quat`` to move it (:func:`look_at_quat` makes the quaternion).
"""

from ucag_jax.sim.scenes.compose import (
    CONTACTS,
    CONTROL_DT,
    CONTROL_HZ,
    EGO_FOVY_DEG,
    FRONT_FOVY_DEG,
    LEGACY_CONTACTS,
    MAX_CONTACT_POINTS,
    MAX_GEOM_PAIRS,
    N_SUBSTEPS,
    ROBOT_PREFIX,
    SCENE_EMBODIMENTS,
    SCENES_DIR,
    TIMESTEP,
    ContactSettings,
    build_xml,
    compile_model,
    look_at_quat,
    names,
    yaw_quat,
)
from ucag_jax.sim.scenes.layouts import TABLE_TOP_Z
from ucag_jax.sim.scenes.objects import ObjectInfo
from ucag_jax.sim.scenes.scene import Scene, SceneStatic, build_all, get_scene

__all__ = [
    "CONTACTS", "CONTROL_DT", "CONTROL_HZ", "ContactSettings", "EGO_FOVY_DEG", "FRONT_FOVY_DEG", "LEGACY_CONTACTS",
    "MAX_CONTACT_POINTS", "MAX_GEOM_PAIRS", "N_SUBSTEPS", "ObjectInfo", "ROBOT_PREFIX", "SCENE_EMBODIMENTS",
    "SCENES_DIR", "Scene", "SceneStatic", "TABLE_TOP_Z", "TIMESTEP", "build_all", "build_xml", "compile_model",
    "get_scene", "look_at_quat", "names", "yaw_quat",
]
