"""Schema-valid :class:`~ucag_jax.data.schema.Episode` s of an expert run's successful environments.

See :mod:`ucag_jax.experts` for the frames, the γ labels (commanded gripper
for robots, thumb–index span for the human hand) and the human hand's
keypoints.

Shapes: B environments, T frames, K views.
"""

from __future__ import annotations

import jax
import numpy as np

from ucag_jax import embodiments
from ucag_jax import layout
from ucag_jax.data import schema
from ucag_jax.experts.rollout import Expert, ExpertRun
from ucag_jax.sim import envs


def to_episodes(env, result: ExpertRun, *, depth: bool = True, rgb: bool = True, paraphrase: int = 0,
                expert: Expert | None = None) -> tuple[list[schema.Episode], int]:
  """Schema-valid :class:`~ucag_jax.data.schema.Episode` s of a run's successful environments.

  Args:
    env: the env the run used.
    result: :func:`run` with ``record=True``.
    depth: keep depth (and, for the human hand, 3-D keypoints); False gives
      the RGB-only variant (``depth_m`` None, xyz channel invalid).
    rgb: keep the rendered images.
    paraphrase: which of the task's training phrasings is ``meta.instruction``
      (the others become ``meta.paraphrases``).
    expert: reuse an :class:`Expert` of this env (hand keypoint FK).

  Returns:
    ``(episodes, n_failed)``.
  """
  if result.frames is None:
    raise ValueError("to_episodes needs a run recorded with record=True")
  expert = expert or Expert(env)
  scene, task = env.scene, env.task
  emb = embodiments.get(scene.embodiment)
  is_hand = emb.family == "human_hand"
  domain = emb.family_record.domain
  fr = result.frames
  arm_valid = np.arange(2) < len(emb.manipulators)
  cmd_mask = np.zeros(layout.COMMAND_DIM, bool) if is_hand else np.asarray(env.robot.command_mask, bool)
  B, T_max = fr["qpos"].shape[:2]
  if is_hand:  # the whole batch at once: one compile per run shape, not one per episode length
    kp_all = expert.keypoints_world(fr["qpos"].reshape(B * T_max, -1)).reshape(B, T_max, 21, 3)
    grip_all = expert.hand_gripper(kp_all.reshape(B * T_max, 21, 3)).reshape(B, T_max)
  else:  # γ of the targets in force at each frame (:mod:`ucag_jax.experts`, "Gripper labels")
    in_force = fr["ctrl_80"].copy()
    if "label_80" in fr:  # noise-injected: the expert's commands (the hand slots carry no noise anyway)
      in_force[:, 1:] = fr["label_80"]
    grip_all = expert.commanded_gripper(in_force.reshape(B * T_max, -1)).reshape(B, T_max, 2) * arm_valid
  episodes = []
  for b in np.flatnonzero(result.success):
    T = int(result.n_frames[b])
    get = lambda k: fr[k][b, :T]
    params = jax.tree_util.tree_map(lambda x: x[b], result.params)
    phrases = task.instructions(params)
    instruction = phrases[paraphrase % len(phrases)]
    others = tuple(p for p in phrases if p != instruction)
    T_wc = get("T_world_cam").astype(np.float32)
    moves = bool(np.abs(T_wc[:, 0] - T_wc[:1, 0]).max() > 1e-6)  # view 0's camera, the motion frame
    channel = np.broadcast_to(arm_valid[None, :, None], (T, 2, 3)).copy()
    if not depth:
      channel[..., 0] = False
    if "label_80" in fr:  # noise-injected: the expert's commands, not the noisy targets executed
      lab = fr["label_80"][b, :T - 1].astype(np.float32)
      command = np.concatenate([lab, lab[-1:]], axis=0)
    else:
      ctrl80 = get("ctrl_80").astype(np.float32)
      command = np.concatenate([ctrl80[1:], ctrl80[-1:]], axis=0)
    extra = {}
    gripper = grip_all[b, :T] if not is_hand else np.repeat(grip_all[b, :T, None], 2, axis=1)  # rows as in Obs
    if is_hand:
      command = np.zeros_like(command)
      kp_w = kp_all[b, :T]  # (T, 21, 3)
      T_cw = np.linalg.inv(T_wc[:, 0].astype(np.float64))  # view 0: world -> camera
      kp_c = np.einsum("tij,tkj->tki", T_cw[:, :3, :3], kp_w) + T_cw[:, None, :3, 3]
      K0 = get("K")[:, 0].astype(np.float64)
      uvw = np.einsum("tij,tkj->tki", K0, kp_c)
      extra["keypoints_px"] = (uvw[..., :2] / uvw[..., 2:3]).astype(np.float32)
      if depth:
        extra["keypoints_cam"] = kp_c.astype(np.float32)
    meta = schema.EpisodeMeta(
        embodiment=scene.embodiment, domain=domain, task=task.name, instruction=instruction, paraphrases=others,
        source="sim", fps=float(envs.CONTROL_HZ), camera_names=tuple(scene.cameras), camera_moves=moves, success=True,
        seed=int(result.seeds[b]), image_size=int(env.image_size),
        named_objects=tuple(task.named_objects(np.asarray(params.choice))))
    ep = schema.Episode(
        meta=meta,
        proprio=np.zeros((T, layout.COMMAND_DIM), np.float32) if is_hand else get("proprio").astype(np.float32),
        proprio_mask=np.zeros(layout.COMMAND_DIM, bool) if is_hand else np.asarray(env.robot.command_mask, bool),
        command=command, command_mask=cmd_mask,
        p0_world=get("p0_world").astype(np.float32), p1_world=get("p1_world").astype(np.float32),
        R_world=get("R_world").astype(np.float32), gripper=gripper.astype(np.float32),
        arm_valid=arm_valid.copy(), channel_valid=channel, T_world_cam=T_wc,
        T_base_cam=get("T_base_cam").astype(np.float32), base_valid=np.asarray(not is_hand),
        K=get("K").astype(np.float32), view_valid=get("view_mask").astype(bool),
        J=np.zeros((T, 2, 9, layout.COMMAND_DIM), np.float32) if is_hand else get("J").astype(np.float32),
        J_valid=np.asarray(not is_hand), frame_valid=np.ones(T, bool),
        rgb=get("rgb").astype(np.uint8) if rgb else None,
        depth_m=get("depth_m").astype(np.float32) if depth else None,
        qpos=get("qpos").astype(np.float64), mocap_pos=get("mocap_pos").astype(np.float64),
        mocap_quat=get("mocap_quat").astype(np.float64), **extra)
    episodes.append(schema.validate_episode(ep, f"{scene.embodiment}/{task.name}/seed {int(result.seeds[b])}"))
  return episodes, int(np.sum(~np.asarray(result.success, bool)))


