"""Helpers shared by test modules (importable because pytest puts tests/ on sys.path)."""

import mujoco
import numpy as np


def random_qpos(m: mujoco.MjModel, rng: np.random.Generator) -> np.ndarray:
  """qpos0 with every hinge/slide joint drawn uniformly in its range (±pi if unlimited)."""
  qpos = m.qpos0.copy()
  for j in range(m.njnt):
    if int(m.jnt_type[j]) in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
      lo, hi = m.jnt_range[j] if m.jnt_limited[j] else (-np.pi, np.pi)
      qpos[m.jnt_qposadr[j]] = rng.uniform(lo, hi)
  return qpos
