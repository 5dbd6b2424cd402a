"""Scripted experts: plan registry, rollouts that succeed, schema-valid episodes, human-hand labels."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ucag_jax import geometry
from ucag_jax import layout
from ucag_jax import experts
from ucag_jax.data import schema
from ucag_jax.experts import hand as hand_lib
from ucag_jax.experts import registry
from ucag_jax.experts import script as script_lib
from ucag_jax.sim import envs
from ucag_jax.sim import tasks

SEEDS = [0, 1, 2, 3]
S = 16  # image side (px): small, the tests read geometry


def _pick_cube_run(embodiment: str):
  env = envs.Env(embodiment, tasks.get_task("pick_cube"), backend="c", image_size=S)
  expert = experts.Expert(env)
  result = experts.run(env, experts.seed_keys(SEEDS), seeds=SEEDS, expert=expert)
  return env, expert, result


@pytest.fixture(scope="module")
def panda_pick():
  return _pick_cube_run("panda")


@pytest.fixture(scope="module")
def hand_pick():
  return _pick_cube_run("human_hand")


# ---- registry ---------------------------------------------------------------------------------


def test_every_single_arm_task_has_a_plan_for_panda_and_the_hand():
  for emb in ("panda", "human_hand"):
    for task in tasks.tasks_for(emb):
      spec = experts.get(task.name, emb)
      assert callable(spec.plan) and spec.task == task.name and spec.tuning is not None


def test_unknown_task_or_family_gives_a_clear_error():
  with pytest.raises(KeyError, match="no expert plan for task 'lift_tray' on 'panda'"):
    experts.get("lift_tray", "panda")
  assert not experts.has_plan("lift_tray", "panda") and experts.has_plan("lift_tray", "aloha")
  with pytest.raises(KeyError, match="unknown task 'fly_away'"):
    experts.register("fly_away", "single_arm")
  with pytest.raises(ValueError, match="unknown embodiment family 'octopus'"):
    experts.register("pick_cube", "octopus")
  with pytest.raises(KeyError, match="no expert plan"):
    experts.Expert(envs.Env("panda", tasks.get_task("lift_tray"), backend="c", image_size=8))


def test_replan_and_end_phases_are_names():
  with pytest.raises(ValueError, match="named by non-empty strings"):
    experts.register("pick_cube", "humanoid", replan_phases=(3,))
  with pytest.raises(ValueError, match="repeat"):
    experts.register("pick_cube", "humanoid", replan_phases=("lift", "lift"))
  with pytest.raises(ValueError, match="end_phase must be a phase name"):
    experts.register("pick_cube", "humanoid", end_phase=2)
  with pytest.raises(TypeError, match="frozen dataclass"):
    experts.register("pick_cube", "humanoid", tuning={"above_m": 0.1})
  assert registry._phase_names(None) == () and registry._phase_names("lift") == ("lift",)
  spec = experts.get("pick_cube", "panda")
  assert spec.replan_phases == () and spec.end_phase is None


def test_end_phase_is_validated_and_sets_the_step_a_success_may_end_the_episode(monkeypatch):
  """``end_phase`` k: a settled success ends the episode from phase k's first step on (default: the
  last phase's). Its effect on a run: tests/test_plans_humanoid.py (the handover's second attempt)."""
  env = envs.Env("panda", tasks.get_task("pick_cube"), backend="c", image_size=S)
  spec = experts.get("pick_cube", "panda")
  expert = experts.Expert(env)
  state = env.reset_batch(experts.seed_keys(SEEDS[:2]))
  scripts = expert.scripts(state, env.observe(state))
  ends = np.asarray(scripts.phase_end)
  np.testing.assert_array_equal(expert.end_start(scripts), ends[:, -2])
  assert scripts.phase_names == ("above", "descend", "approach", "close", "lift", "hold")
  for name, want in (("approach", ends[:, 1]), ("above", np.zeros(2))):
    monkeypatch.setitem(registry._SPECS, ("pick_cube", "single_arm"), dataclasses.replace(spec, end_phase=name))
    assert experts.Expert(env).end_phase == name
    np.testing.assert_array_equal(experts.Expert(env).end_start(scripts), want)
  monkeypatch.setitem(registry._SPECS, ("pick_cube", "single_arm"), dataclasses.replace(spec, end_phase="hover"))
  with pytest.raises(KeyError, match="no phase 'hover'"):
    experts.Expert(env).end_start(scripts)


def test_registering_a_task_twice_raises():
  with pytest.raises(ValueError, match="already registered"):
    experts.register("pick_cube", "single_arm")(lambda *a: None)
  spec = experts.get("pick_cube", "panda")
  experts.register("pick_cube", "single_arm", tuning=spec.tuning)(spec.plan)  # the same plan again: fine
  assert experts.get("pick_cube", "panda") == spec


def test_splice_keeps_the_phases_before_the_replan():
  """Two phases, two manipulators: per-phase fields are spliced along the phase axis only (the
  per-manipulator yaw targets, also of length 2, are the new plan's whole)."""
  def batched(target, gamma, yaw):
    s = experts.script_from_phases([experts.Phase(jnp.full(3, target), gamma, 4),
                                    experts.Phase(jnp.full(3, target + 1.0), gamma, 6)],
                                   yaw_target_rad=jnp.array([yaw, yaw + 1.0]))
    return jax.tree_util.tree_map(lambda x: x[None], s)
  old, new = batched(0.0, 1.0, 0.1), batched(10.0, 0.0, 0.5)
  out = script_lib.splice_from(old, new, 1)
  np.testing.assert_allclose(out.target_world[0, :, 0, 0], [0.0, 11.0])
  np.testing.assert_allclose(out.gamma[0, :, 0], [1.0, 0.0])
  np.testing.assert_allclose(out.yaw_target_rad[0], [0.5, 1.5])
  np.testing.assert_array_equal(out.phase_end, old.phase_end)


def test_several_replan_phases_replan_in_order_keeping_earlier_phases(monkeypatch):
  """Re-plan phases "approach" and "lift" (2 and 4) of panda pick_cube (its targets follow the cube):
  the re-plan at 2 keeps phases 0-1 of the first plan, the one at 4 keeps phases 0-3 of the first
  re-plan; run() re-plans at both phases' first steps, in order."""
  spec = experts.get("pick_cube", "panda")
  monkeypatch.setitem(registry._SPECS, ("pick_cube", "single_arm"),
                      dataclasses.replace(spec, replan_phases=("approach", "lift")))
  env = envs.Env("panda", tasks.get_task("pick_cube"), backend="c", image_size=S)
  expert = experts.Expert(env)
  assert expert.replan_phases == ("approach", "lift")
  state = env.reset_batch(experts.seed_keys(SEEDS[:1]))
  obs = env.observe(state)
  first = expert.scripts(state, obs)
  ends = np.asarray(first.phase_end)[0]
  assert expert.replan_steps(first) == (int(ends[1]), int(ends[3]))
  p1, R = expert.controller.anchors(state, obs)[1], np.asarray(obs.R_world)
  st = env.scene.static
  cubes = [st.object_index(n) for n in tasks.single_arm.CUBES]

  def moved(dx):
    q = np.array(state.qpos)
    for i in cubes:
      q[0, st.object_qpos_adr[i]] += dx
    return dataclasses.replace(state, qpos=q)

  a = expert.replan(first, moved(0.03), p1, R, phase="approach")
  b = expert.replan(a, moved(-0.02), p1, R, phase="lift")
  t0, ta, tb = (np.asarray(s.target_world)[0, :, 0] for s in (first, a, b))
  np.testing.assert_array_equal(ta[:2], t0[:2])
  np.testing.assert_allclose(ta[2:, 0] - t0[2:, 0], 0.03, atol=1e-5)
  np.testing.assert_array_equal(tb[:4], ta[:4])
  np.testing.assert_allclose(tb[4:, 0] - t0[4:, 0], -0.02, atol=1e-5)
  with pytest.raises(ValueError, match="not a re-plan phase"):
    expert.replan(first, state, p1, R, phase="close")
  calls = []
  real = expert.replan
  monkeypatch.setattr(expert, "replan", lambda s, st_, p, r, phase=None: calls.append(phase) or real(s, st_, p, r, phase))
  experts.run(env, experts.seed_keys(SEEDS[:1]), record=False, expert=expert)
  assert calls == ["approach", "lift"]
  monkeypatch.setitem(registry._SPECS, ("pick_cube", "single_arm"),
                      dataclasses.replace(spec, replan_phases=("lift", "approach")))
  with pytest.raises(ValueError, match="not in the order they come"):
    experts.Expert(env).replan_steps(first)
  monkeypatch.setitem(registry._SPECS, ("pick_cube", "single_arm"), dataclasses.replace(spec, replan_phases=("above",)))
  with pytest.raises(ValueError, match="its first phase"):
    experts.Expert(env).replan_steps(first)


def test_script_from_phases_shapes_and_errors():
  p = jnp.array([0.1, 0.2, 0.9])
  script = experts.script_from_phases([experts.Phase(p, 1.0, 5, align=(True, False), name="reach"),
                                       experts.Phase(jnp.stack([p, p]), 0.0, 7, max_step_m=0.01)])
  assert script.target_world.shape == (2, 2, 3) and script.gamma.shape == (2, 2)
  np.testing.assert_array_equal(script.phase_end, [5, 12])
  np.testing.assert_array_equal(script.align, [[True, False], [False, False]])
  np.testing.assert_allclose(script.max_step_m, [script_lib.DEFAULT_MAX_STEP_M, 0.01])
  assert int(script_lib.phase_at(script, jnp.asarray(4))) == 0 and int(script_lib.phase_at(script, jnp.asarray(5))) == 1
  assert script.phase_names == ("reach", "") and script.phase_index("reach") == 0
  with pytest.raises(KeyError, match="no phase ''"):
    script.phase_index("")
  with pytest.raises(ValueError, match="phase names repeat"):
    experts.script_from_phases([experts.Phase(p, 1.0, 5, name="a"), experts.Phase(p, 1.0, 5, name="a")])
  with pytest.raises(ValueError, match="at least one phase"):
    experts.script_from_phases([])
  with pytest.raises(ValueError, match="target_world must have shape"):
    experts.script_from_phases([experts.Phase(jnp.zeros(2), 1.0, 3)])


# ---- rollouts and episodes -----------------------------------------------------------------------


def test_panda_pick_succeeds_and_ends_after_settling(panda_pick):
  env, expert, res = panda_pick
  assert res.success.all(), res.success
  assert (res.success_step > 0).all()
  # Ended in the last phase, once success had held for the settle steps.
  assert (res.n_steps >= res.success_step + expert.settle_steps - 1).all()
  assert (res.n_frames <= res.frames["qpos"].shape[1]).all()


def test_panda_episodes_validate_and_carry_commands(panda_pick):
  env, expert, res = panda_pick
  episodes, n_failed = experts.to_episodes(env, res, expert=expert)
  assert n_failed == 0 and len(episodes) == len(SEEDS)
  for ep, seed in zip(episodes, SEEDS):
    schema.validate_episode(ep)
    m = ep.meta
    assert (m.embodiment, m.domain, m.task, m.seed, m.image_size) == ("panda", "single_arm", "pick_cube", seed, S)
    assert m.camera_names == tuple(env.scene.cameras) and not m.camera_moves
    params = jax.tree_util.tree_map(lambda x, s=SEEDS.index(seed): x[s], res.params)
    assert m.instruction == env.task.instruction(params, 0)
    assert set(m.paraphrases) | {m.instruction} == set(env.task.instructions(params))
    np.testing.assert_array_equal(ep.command_mask, env.robot.command_mask)
    assert ep.base_valid and ep.J_valid and ep.arm_valid.tolist() == [True, False]
    # command[t] = the joint targets in force after step t (the last frame holds them).
    ctrl80 = res.frames["ctrl_80"][SEEDS.index(seed), :ep.length]
    np.testing.assert_allclose(ep.command[:-1], ctrl80[1:], atol=1e-6)
    np.testing.assert_allclose(ep.command[-1], ctrl80[-1], atol=1e-6)
    assert ep.rgb.shape == (ep.length, 2, S, S, 3) and ep.depth_m is not None
    assert ep.gripper[0, 0] > 0.9 and ep.gripper[-1, 0] < 0.7  # opened at the start, closed on the cube


def test_episodes_store_the_objects_the_instruction_names(panda_pick):
  env, expert, res = panda_pick
  episodes, _ = experts.to_episodes(env, res, rgb=False, expert=expert)
  for ep, b in zip(episodes, range(len(SEEDS))):
    choice = np.asarray(res.params.choice)[b]
    assert ep.meta.named_objects == env.task.named_objects(choice)
    (cube,) = ep.meta.named_objects
    assert cube.startswith("cube_") and cube.removeprefix("cube_") in ep.meta.instruction


def test_robot_gripper_labels_are_the_commanded_gripper_and_translate_back(panda_pick):
  """γ = the gripper target in force (1 open before the grasp, 0 from the close command on), not
  the measured opening (~0.5 on the cube); a label chunk through ``translate`` gives back the
  commanded gripper slot of the command chunk."""
  from ucag_jax import anchors, translation
  env, expert, res = panda_pick
  episodes, _ = experts.to_episodes(env, res, rgb=False, expert=expert)
  state = env.reset_batch(experts.seed_keys(SEEDS))
  scripts = expert.scripts(state, env.observe(state))
  ends, gamma = np.asarray(scripts.phase_end), np.asarray(scripts.gamma)[..., 0]  # (B, P)
  hand = np.asarray(env.robot.hand_slot[0])
  for b, ep in enumerate(episodes):
    k = int(np.argmax(gamma[b] == 0.0))  # the first phase that closes (pick_cube never reopens)
    assert k > 0 and (gamma[b, k:] == 0).all()
    close = int(ends[b, k - 1])  # its first step: the command of that step is the closed gripper
    np.testing.assert_allclose(ep.gripper[:close + 1, 0], 1.0, atol=1e-6)
    np.testing.assert_allclose(ep.gripper[close + 1:, 0], 0.0, atol=1e-6)
    measured = res.frames["gripper"][b, :ep.length, 0]
    assert measured[-1] > 0.2  # the fingers rest on the cube: the opening would not say "closed"
    np.testing.assert_array_equal(ep.gripper[:, 1], 0.0)  # no second arm
    for t in (0, close - 5, close, ep.length - 3):
      g, gmask = anchors.motion_chunk(ep.p0_world, ep.p1_world, ep.R_world, ep.gripper, ep.T_world_cam[:, 0], t,
                                      arm_valid=ep.arm_valid)
      cmd, _ = translation.translate(g, (ep.proprio[t], ep.proprio_mask), ep.T_base_cam[t, 0], ep.J[t],
                                     motion_mask=gmask, robot=env.robot)
      rows = np.asarray(gmask)[:, 8]  # steps whose γ is labelled (inside the episode)
      want = ep.command[t:t + layout.HORIZON][:, hand]
      np.testing.assert_allclose(np.asarray(cmd)[rows][:, hand], want[:rows.sum()], atol=1e-6)


def test_random_start_poses_stay_near_home_within_limits_and_keep_the_layout():
  env = envs.Env("panda", tasks.get_task("pick_cube"), backend="c", image_size=S)
  sigma = 0.3
  keys = experts.seed_keys(SEEDS)
  home, noisy = env.reset_batch(keys), env.reset_batch(keys, start_noise_rad=sigma)
  again = env.reset_batch(keys, start_noise_rad=sigma)
  robot = env.robot
  arm = np.asarray(robot.command_mask) & layout.command_block_mask(("left_arm",))
  adr = np.asarray(robot.slot_qpos_adr)[arm]
  d = np.asarray(noisy.qpos)[:, adr] - np.asarray(home.qpos)[:, adr]
  assert np.abs(d).max() <= sigma + 1e-9 and np.abs(d).mean() > 0.25 * sigma  # spread over ±σ
  assert (np.asarray(noisy.qpos)[:, adr] >= np.asarray(robot.q_lo)[arm] - 1e-9).all()
  assert (np.asarray(noisy.qpos)[:, adr] <= np.asarray(robot.q_hi)[arm] + 1e-9).all()
  np.testing.assert_array_equal(np.asarray(again.qpos), np.asarray(noisy.qpos))  # by key
  np.testing.assert_array_equal(np.asarray(noisy.task.object_qpos), np.asarray(home.task.object_qpos))
  others = np.setdiff1d(np.arange(env.model.nq), adr)
  np.testing.assert_allclose(np.asarray(noisy.qpos)[:, others], np.asarray(home.qpos)[:, others], atol=1e-9)
  # The arm's actuator targets are the start pose (it holds it), the gripper's are home's.
  tgt = np.asarray(experts.targets_80(env, jnp.asarray(noisy.ctrl)))
  np.testing.assert_allclose(tgt[:, arm], np.asarray(noisy.qpos)[:, adr], atol=1e-9)
  np.testing.assert_array_equal(np.asarray(noisy.ctrl)[:, ~np.isin(np.arange(env.model.nu), env.slot_act[arm])],
                                np.asarray(home.ctrl)[:, ~np.isin(np.arange(env.model.nu), env.slot_act[arm])])
  with pytest.raises(ValueError, match="start_noise_rad"):
    env.reset_batch(keys, start_noise_rad=-0.1)


def test_the_expert_succeeds_from_random_start_poses(panda_pick):
  env, expert, clean = panda_pick
  res = experts.run(env, experts.seed_keys(SEEDS), seeds=SEEDS, expert=expert, start_noise_rad=0.3)
  assert res.success.all() and res.start_noise_rad == 0.3
  assert np.abs(res.frames["proprio"][:, 0] - clean.frames["proprio"][:, 0]).max() > 0.1  # not from home
  # No jump: the first step moves the arm no more than the clean run's first step does (+ slack).
  step0 = np.abs(res.frames["proprio"][:, 1] - res.frames["proprio"][:, 0]).max()
  assert step0 < np.abs(clean.frames["proprio"][:, 1] - clean.frames["proprio"][:, 0]).max() + 0.05


def test_rollouts_are_deterministic_by_seed(panda_pick):
  env, expert, res = panda_pick
  # Same batch size as the fixture's run: nothing recompiles.
  again = experts.run(env, experts.seed_keys(SEEDS), seeds=SEEDS, expert=expert)
  np.testing.assert_array_equal(again.n_frames, res.n_frames)
  np.testing.assert_array_equal(again.success_step, res.success_step)
  np.testing.assert_allclose(again.frames["qpos"], res.frames["qpos"], atol=1e-9)
  other = experts.run(env, experts.seed_keys([7, 8, 9, 10]), record=False, expert=expert)
  assert not np.allclose(np.asarray(other.params.object_qpos), np.asarray(res.params.object_qpos))


def test_noise_injection_perturbs_the_executed_arm_targets_and_labels_the_experts_commands(panda_pick):
  env, expert, clean = panda_pick
  sigma = 0.01
  res = experts.run(env, experts.seed_keys(SEEDS), seeds=SEEDS, expert=expert, action_noise_rad=sigma)
  assert res.action_noise_rad == sigma and res.success.sum() >= len(SEEDS) - 1  # the expert recovers
  assert not np.allclose(res.frames["qpos"][:, 20], clean.frames["qpos"][:, 20])  # off the clean path
  episodes, _ = experts.to_episodes(env, res, expert=expert)
  arm = np.asarray(env.robot.command_mask) & layout.command_block_mask(("left_arm",))
  for ep, b in zip(episodes, np.flatnonzero(res.success)):
    executed = res.frames["ctrl_80"][b, 1:ep.length]  # the targets in force after each step
    diff = executed[:, arm] - ep.command[:-1, arm]  # executed - labelled = the noise (no clipping here)
    assert 0.7 * sigma < diff.std() < 1.3 * sigma and abs(diff.mean()) < 0.2 * sigma
    np.testing.assert_allclose(executed[:, ~arm], ep.command[:-1, ~arm], atol=1e-6)  # gripper: no noise
  again = experts.run(env, experts.seed_keys(SEEDS), seeds=SEEDS, expert=expert, action_noise_rad=sigma)
  np.testing.assert_array_equal(again.frames["label_80"], res.frames["label_80"])  # by seed
  with pytest.raises(ValueError, match="action_noise_rad"):
    experts.run(env, experts.seed_keys(SEEDS), expert=expert, action_noise_rad=-0.1)


def test_human_hand_episodes_have_no_commands_and_camera_frame_keypoints(hand_pick):
  env, expert, res = hand_pick
  assert res.success.all(), res.success
  episodes, n_failed = experts.to_episodes(env, res, expert=expert)
  assert n_failed == 0
  for ep in episodes:
    schema.validate_episode(ep)
    assert ep.meta.domain == "human" and ep.meta.camera_moves
    assert not ep.command_mask.any() and not ep.command.any() and not ep.proprio_mask.any()
    assert not ep.base_valid and not ep.J_valid
    assert ep.keypoints_cam.shape == (ep.length, 21, 3) and ep.keypoints_px.shape == (ep.length, 21, 2)
    # keypoints_px is keypoints_cam through view 0's intrinsics ...
    uv = jax.vmap(jax.vmap(geometry.project, in_axes=(None, 0)))(jnp.asarray(ep.K[:, 0]), jnp.asarray(ep.keypoints_cam))[0]
    np.testing.assert_allclose(np.asarray(uv), ep.keypoints_px, atol=1e-3)
    # ... and keypoints_cam is the world hand in view 0's (moving) camera frame: the wrist is p0.
    T_cw = np.linalg.inv(ep.T_world_cam[:, 0].astype(np.float64))
    p0_cam = np.einsum("tij,tj->ti", T_cw[:, :3, :3], ep.p0_world[:, 0]) + T_cw[:, :3, 3]
    np.testing.assert_allclose(ep.keypoints_cam[:, 0], p0_cam, atol=1e-4)
    assert np.all(ep.keypoints_cam[:, :, 2] > 0)  # in front of the egocentric camera
  cam_path = np.asarray(res.frames["T_world_cam"][0, :, 0, :3, 3])
  assert np.ptp(cam_path, axis=0).max() > 1e-3  # the egocentric camera moved


def test_human_hand_gripper_label_uses_its_own_open_and_closed_distances(hand_pick):
  env, expert, res = hand_pick
  closed_m, open_m = hand_lib.hand_grip_span_m(env.scene)
  assert 0.02 < closed_m < 0.06 < open_m < 0.13
  episodes, _ = experts.to_episodes(env, res, rgb=False, expert=expert)
  for ep in episodes:
    kp = expert.keypoints_world(ep.qpos)
    d = np.linalg.norm(kp[:, 4] - kp[:, 8], axis=-1)
    np.testing.assert_allclose(ep.gripper[:, 0], np.clip((d - closed_m) / (open_m - closed_m), 0, 1), atol=1e-5)
    np.testing.assert_array_equal(ep.gripper[:, 0], ep.gripper[:, 1])
    assert ep.gripper[0, 0] > 0.95 and ep.gripper[:, 0].min() < 0.4  # open at home, closed round the cube


def test_human_hand_rgb_only_variant(hand_pick):
  env, expert, res = hand_pick
  episodes, _ = experts.to_episodes(env, res, depth=False, expert=expert)
  ep = schema.validate_episode(episodes[0])
  assert ep.depth_m is None and ep.keypoints_cam is None and ep.keypoints_px is not None
  assert not ep.channel_valid[..., 0].any() and ep.channel_valid[:, 0, 1:].all()
  assert not ep.channel_valid[:, 1].any()  # one hand


def test_to_episodes_needs_a_recorded_run(panda_pick):
  env, expert, _ = panda_pick
  res = experts.run(env, experts.seed_keys(SEEDS), record=False, expert=expert)
  assert res.frames is None
  with pytest.raises(ValueError, match="record=True"):
    experts.to_episodes(env, res, expert=expert)


def test_failed_episodes_are_counted_not_stored(panda_pick):
  env, expert, res = panda_pick
  forced = experts.ExpertRun(**{**res.__dict__, "success": np.array([True, False, True, False])})
  episodes, n_failed = experts.to_episodes(env, forced, rgb=False, expert=expert)
  assert n_failed == 2 and [e.meta.seed for e in episodes] == [SEEDS[0], SEEDS[2]]
  assert episodes[0].rgb is None


@pytest.mark.slow  # ~20 s: another scene compile; experiments/expert_success.py covers every task
def test_panda_push_moves_the_cube_to_its_side():
  env = envs.Env("panda", tasks.get_task("push_cube"), backend="c", image_size=8)
  res = experts.run(env, experts.seed_keys([0, 1]), record=False)
  assert res.success.all(), res.success
