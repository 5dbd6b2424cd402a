"""C MuJoCo physics behind the backend interface of :class:`~ucag_jax.sim.envs.Env` (the engine on a CPU).

Same functions as :mod:`ucag_jax.sim.physics_mjx`, batched over B environments
on the host: ``load(model) -> sys``; ``init(sys, qpos, ctrl, mocap_pos,
mocap_quat) -> physics``; ``step(sys, physics, ctrl, mocap_pos, mocap_quat,
n_substeps) -> physics``; ``qpos(sys, physics)``; ``poses(sys, physics,
mocap_pos, mocap_quat)``. ``physics`` is the ``mjSTATE_FULLPHYSICS`` vector per
environment ``(B, nstate)`` float64; stepping runs ``mujoco.rollout``, threaded
over environments. Mocap poses are not part of that state: the caller passes
them (the moving camera's path is a function of time).

Shapes: B environments, nq/nu model sizes, M mocap bodies, G geoms, C cameras.
"""

from __future__ import annotations

import dataclasses
import os

import mujoco
import numpy as np

NAME = "c"
#: What ``physics`` holds per environment.
STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
_CTRL_SPEC = int(mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_MOCAP_POS
                 | mujoco.mjtState.mjSTATE_MOCAP_QUAT)


def available_cpus() -> int:
  """CPUs this process may run on (respects ``taskset`` / cgroup affinity; ``os.cpu_count`` does not)."""
  try:
    return max(1, len(os.sched_getaffinity(0)))
  except (AttributeError, OSError):
    return os.cpu_count() or 1


@dataclasses.dataclass(eq=False)
class System:
  """The model and the host-side ``MjData`` s the C engine works in.

  Attributes:
    model: the compiled ``mujoco.MjModel``.
    datas: one ``MjData`` per rollout thread.
    scratch: an ``MjData`` for host-side resets and kinematics.
    nstate: size of one environment's physics state.
  """

  model: mujoco.MjModel
  datas: list
  scratch: mujoco.MjData
  nstate: int


def load(model: mujoco.MjModel, nthread: int | None = None) -> System:
  """The C engine's :class:`System` for ``model`` (``nthread`` rollout threads; default every CPU)."""
  n = nthread or available_cpus()
  return System(model=model, datas=[mujoco.MjData(model) for _ in range(n)], scratch=mujoco.MjData(model),
                nstate=mujoco.mj_stateSize(model, STATE_SPEC))


def init(sys: System, qpos: np.ndarray, ctrl: np.ndarray, mocap_pos: np.ndarray | None,
         mocap_quat: np.ndarray | None) -> np.ndarray:
  """Environments at rest at ``qpos (B, nq)`` holding ``ctrl (B, nu)``, after ``mj_forward``.

  ``mocap_pos (B, M, 3)``, ``mocap_quat (B, M, 4)``: None when the model has
  no mocap bodies. Returns ``physics (B, nstate)``.
  """
  m, d = sys.model, sys.scratch
  B = qpos.shape[0]
  phys = np.zeros((B, sys.nstate))
  for b in range(B):
    mujoco.mj_resetData(m, d)
    d.qpos[:], d.ctrl[:] = qpos[b], ctrl[b]
    if m.nmocap:
      d.mocap_pos[:], d.mocap_quat[:] = mocap_pos[b], mocap_quat[b]
    mujoco.mj_forward(m, d)
    mujoco.mj_getState(m, d, phys[b], STATE_SPEC)
  return phys


def step(sys: System, physics: np.ndarray, ctrl: np.ndarray, mocap_pos: np.ndarray | None,
         mocap_quat: np.ndarray | None, n_substeps: int) -> np.ndarray:
  """``n_substeps`` physics steps of every environment holding ``ctrl (B, nu)`` (and the mocap
  poses, ``(B, M, 3)`` / ``(B, M, 4)`` or None); returns the next ``physics (B, nstate)``."""
  from mujoco import rollout  # noqa: PLC0415  (its thread pool starts on import)
  m = sys.model
  B = physics.shape[0]
  control = ctrl
  if m.nmocap:
    control = np.concatenate([ctrl, np.asarray(mocap_pos, np.float64).reshape(B, -1),
                              np.asarray(mocap_quat, np.float64).reshape(B, -1)], axis=-1)
  control = np.repeat(control[:, None], n_substeps, axis=1)
  spec = _CTRL_SPEC if m.nmocap else int(mujoco.mjtState.mjSTATE_CTRL)
  out, _ = rollout.rollout(m, sys.datas, physics, control, control_spec=spec, nstep=n_substeps,
                           persistent_pool=False)
  return out[:, -1].copy()


def qpos(sys: System, physics: np.ndarray) -> np.ndarray:
  """``(B, nq)`` joint positions of every environment's state."""
  m, d = sys.model, sys.scratch
  out = np.zeros((physics.shape[0], m.nq))
  for b in range(physics.shape[0]):
    mujoco.mj_setState(m, d, physics[b], STATE_SPEC)
    out[b] = d.qpos
  return out


def poses(sys: System, physics: np.ndarray, mocap_pos: np.ndarray | None, mocap_quat: np.ndarray | None):
  """Geom and camera poses ``(B, G, 3), (B, G, 3, 3), (B, C, 3), (B, C, 3, 3)`` (kinematics of each state)."""
  m, d = sys.model, sys.scratch
  B = physics.shape[0]
  gx, gm = np.zeros((B, m.ngeom, 3)), np.zeros((B, m.ngeom, 3, 3))
  cx, cm = np.zeros((B, m.ncam, 3)), np.zeros((B, m.ncam, 3, 3))
  for b in range(B):
    mujoco.mj_setState(m, d, physics[b], STATE_SPEC)
    if m.nmocap:
      d.mocap_pos[:], d.mocap_quat[:] = mocap_pos[b], mocap_quat[b]
    mujoco.mj_kinematics(m, d)
    mujoco.mj_camlight(m, d)
    gx[b], gm[b] = d.geom_xpos, d.geom_xmat.reshape(-1, 3, 3)
    cx[b], cm[b] = d.cam_xpos, d.cam_xmat.reshape(-1, 3, 3)
  return gx, gm, cx, cm
