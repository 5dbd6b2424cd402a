"""A synthetic, schema-valid Episode built with plain numpy (every field present), for data tests."""

import numpy as np

from ucag_jax.data import schema


def make_episode(T: int = 12, K: int = 2, S: int = 16, seed: int = 0, task: str = "pick_cube",
                 embodiment: str = "panda", domain: str = "single_arm", source: str = "sim",
                 nq: int = 9, M: int = 1) -> schema.Episode:
  """Random but valid values in every array; cameras look at the anchors so they project in view."""
  rng = np.random.default_rng(seed)
  f32 = np.float32
  p1 = np.zeros((T, 2, 3), f32)
  p1[:, 0] = np.array([0.5, 0.0, 0.2]) + 0.01 * np.cumsum(rng.normal(size=(T, 3)), 0)
  p1[:, 1] = p1[:, 0] + np.array([0.0, 0.3, 0.0])
  p0 = p1 + np.array([0.0, 0.0, 0.1], f32)
  R = np.broadcast_to(np.eye(3, dtype=f32), (T, 2, 3, 3)).copy()
  # Camera 1.2 m in front of the table looking along -x (OpenCV axes: x = -y_w, y = -z_w, z = -x_w).
  R_wc = np.array([[0, 0, -1], [-1, 0, 0], [0, -1, 0]], f32)
  T_wc = np.eye(4, dtype=f32)
  T_wc[:3, :3] = R_wc
  T_wc[:3, 3] = [1.7, 0.0, 0.2]
  T_world_cam = np.broadcast_to(T_wc, (T, K, 4, 4)).copy()
  Kmat = np.array([[S, 0, S / 2], [0, S, S / 2], [0, 0, 1]], f32)
  cmask = np.zeros(80, bool)
  cmask[:7] = True
  cmask[20] = True
  proprio = np.where(cmask, rng.normal(size=(T, 80)), 0).astype(f32)
  meta = schema.EpisodeMeta(embodiment=embodiment, domain=domain, task=task,
                            instruction=f"{task.replace('_', ' ')} please", paraphrases=("do it",),
                            source=source, fps=20.0, camera_names=tuple(f"cam{k}" for k in range(K)),
                            camera_moves=False, success=True, seed=seed, image_size=S)
  return schema.Episode(
      meta=meta, proprio=proprio, proprio_mask=cmask.copy(),
      command=(proprio + 0.01).astype(f32), command_mask=cmask.copy(),
      p0_world=p0, p1_world=p1, R_world=R, gripper=rng.uniform(0, 1, (T, 2)).astype(f32),
      arm_valid=np.array([True, False]), channel_valid=np.ones((T, 2, 3), bool),
      T_world_cam=T_world_cam, T_base_cam=T_world_cam.copy(), base_valid=np.array(True),
      K=np.broadcast_to(Kmat, (T, K, 3, 3)).copy(), view_valid=np.ones((T, K), bool),
      J=rng.normal(size=(T, 2, 9, 80)).astype(f32), J_valid=np.array(True),
      frame_valid=np.ones(T, bool),
      rgb=rng.integers(0, 256, (T, K, S, S, 3), dtype=np.uint8),
      depth_m=rng.uniform(0.5, 2.0, (T, K, S, S)).astype(f32),
      qpos=rng.normal(size=(T, nq)), mocap_pos=rng.normal(size=(T, M, 3)),
      mocap_quat=rng.normal(size=(T, M, 4)),
      keypoints_cam=rng.normal(size=(T, 21, 3)).astype(f32),
      keypoints_px=rng.uniform(0, S, (T, 21, 2)).astype(f32))
