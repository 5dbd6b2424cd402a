"""A robot registered at run time gets a scene, tasks and an Env: one ``embodiments.register`` call.

The robot is built here from the panda's MJCF under another name (its joints,
sites and camera renamed, so nothing of the panda's registration is reused),
written to a temporary directory, registered with a scene spec that stands it
at another place at the table, and driven through ``Env`` on the C backend by
the scripted pick (the family's pick_cube expert, ``ucag_jax.experts``). No
file of the package is touched.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from ucag_jax import embodiments
from ucag_jax import experts
from ucag_jax import families
from ucag_jax import layout
from ucag_jax.eval import suites
from ucag_jax.sim import envs
from ucag_jax.sim import scenes
from ucag_jax.sim import tasks

NAME = "test_arm"
SEEDS = (0, 1)


def _renamed_panda(tmp_path):
  """The panda MJCF with every joint, site and camera name prefixed ``ta_``."""
  xml = (embodiments.ASSETS_DIR / "panda.xml").read_text()
  for kind in ("joint", "site", "camera"):
    for name in set(re.findall(rf'<{kind}\b[^>]*\bname="([^"]+)"', xml)):
      xml = re.sub(rf'"{re.escape(name)}"', f'"ta_{name}"', xml)
  path = tmp_path / "test_arm.xml"
  path.write_text(xml.replace('model="panda"', 'model="test_arm"'))
  return path


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
  path = _renamed_panda(tmp_path_factory.mktemp("robot"))
  home = dict(zip([f"ta_joint{i}" for i in range(1, 8)], (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)))
  emb = embodiments.register(
      NAME, path, family="single_arm", base_site="ta_base",
      manipulators=[embodiments.Manipulator(
          p0_site="ta_p0", p1_site="ta_p1", arm_joints=tuple(f"ta_joint{i}" for i in range(1, 8)),
          hand_joints=("ta_finger_joint1",), hand_open=(0.04,), hand_closed=(0.0,))],
      cameras=("ta_wrist_cam",),
      scene=embodiments.SceneSpec(base_xyz_m=(-0.47, 0.03, 0.0), base_yaw_rad=0.05,
                                  home={**home, "ta_finger_joint1": 0.04, "ta_finger_joint2": 0.04},
                                  views=("front", "ta_wrist_cam")))
  yield emb
  embodiments.unregister(NAME)


def test_registration_gives_a_scene_and_the_family_tasks(robot):
  assert robot.family_record is families.get("single_arm")
  assert NAME in scenes.names()
  scene = scenes.get_scene(NAME)
  assert scene.xml_path is None  # composed in memory
  assert scene.cameras == ("front", "robot/ta_wrist_cam")
  assert scene.objects == scenes.get_scene("panda").objects  # the family's table
  np.testing.assert_array_equal(layout.command_mask(NAME), layout.command_mask("panda"))
  assert [t.name for t in tasks.tasks_for(NAME)] == [t.name for t in tasks.tasks_for("panda")]
  assert [i.name for i in suites.for_embodiment(NAME).items] == [f"{NAME}/{t.name}" for t in tasks.tasks_for(NAME)]
  # The base stands where the scene spec says (x, y world; z above the table top).
  d = scene.make_data()
  base = d.site(scene.robot_prefix + "ta_base").xpos
  np.testing.assert_allclose(base, (-0.47, 0.03, scenes.TABLE_TOP_Z), atol=1e-9)


def test_a_scene_spec_naming_what_the_model_lacks_is_refused(robot):
  spec = embodiments.SceneSpec(base_xyz_m=(0, 0, 0), views=("front", "no_such_cam"))
  with pytest.raises(embodiments.EmbodimentError, match="no_such_cam"):
    embodiments.register(NAME + "_bad", robot.mjcf_path, family="single_arm", base_site="ta_base",
                         manipulators=robot.manipulators, cameras=robot.cameras, scene=spec)


def test_scripted_pick_through_env_on_the_c_backend(robot):
  """The family's pick_cube expert drives the new robot through Env.reset / Env.step: the task succeeds."""
  env = envs.Env(NAME, tasks.get_task("pick_cube"), backend="c", image_size=32, nthread=1)
  run = experts.run(env, experts.seed_keys(SEEDS), record=False)
  assert np.asarray(run.success).all(), run.success
