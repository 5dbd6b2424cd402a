"""FK and site Jacobians against MuJoCo's C implementation, in float64."""

import pathlib

import dm_control
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from ucag_jax import embodiments
from ucag_jax import kinematics as K
from _util import random_qpos

pytestmark = pytest.mark.usefixtures("x64")
TOL = 1e-6  # the bound; we see ~1e-15

JACO = pathlib.Path(dm_control.__file__).parent / "third_party" / "kinova" / "jaco_arm.xml"

# Hinge + slide joints, two joints on one body, joint anchors off the body
# origin, rotated bodies/sites, nonzero references (qpos0 via `ref`).
ODD_XML = """
<mujoco>
  <worldbody>
    <body name="a" pos="0.1 -0.2 0.3" quat="0.9 0.1 -0.3 0.2">
      <joint name="j0" type="hinge" axis="0.3 1 0.2" pos="0.05 0 0.01" ref="0.4"/>
      <joint name="j1" type="slide" axis="1 0.2 0" ref="-0.1"/>
      <geom size="0.02"/>
      <body name="b" pos="0 0.2 0" euler="10 20 30">
        <geom size="0.02"/>
        <site name="mid" pos="0.01 0.02 0.03" euler="5 -5 40"/>
        <body name="c" pos="0.1 0 0.1">
          <joint name="j2" type="hinge" axis="0 0 1" pos="-0.02 0.01 0"/>
          <joint name="j3" type="hinge" axis="1 0 0"/>
          <geom size="0.02"/>
          <site name="tip" pos="0.1 0 0"/>
        </body>
      </body>
    </body>
    <body name="free_box" pos="1 1 1"><freejoint/><geom size="0.1 0.1 0.1" type="box"/></body>
  </worldbody>
</mujoco>
"""


def _models():
  out = {}
  for name in embodiments.names():
    emb = embodiments.get(name)
    m = emb.model()
    out[name] = (m, [m.site(i).name for i in range(m.nsite)])
  jaco = mujoco.MjModel.from_xml_path(str(JACO))
  out["dm_control_jaco"] = (jaco, ["wristsite"])
  odd = mujoco.MjModel.from_xml_string(ODD_XML)
  out["odd"] = (odd, ["tip", "mid"])
  return out


MODELS = _models()


def _mujoco_reference(m, sites, qpos):
  d = mujoco.MjData(m)
  d.qpos[:] = qpos
  mujoco.mj_kinematics(m, d)
  mujoco.mj_comPos(m, d)
  pos, R, jac = [], [], []
  for s in sites:
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s)
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jp, jr, sid)
    pos.append(d.site_xpos[sid].copy())
    R.append(d.site_xmat[sid].reshape(3, 3).copy())
    jac.append(np.concatenate([jp, jr]))
  return np.array(pos), np.array(R), np.array(jac)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_fk_and_jacobian_match_mujoco(name):
  m, sites = MODELS[name]
  chain = K.chain_from_model(m, sites)
  rng = np.random.default_rng(0)
  f = jax.jit(K.fk_and_jacobian)
  for _ in range(5):
    qpos = random_qpos(m, rng)
    pos_ref, R_ref, jac_ref = _mujoco_reference(m, sites, qpos)
    q = K.q_from_qpos(chain, jnp.asarray(qpos))
    pos, R, jac = f(chain, q)
    assert pos.dtype == jnp.float64
    np.testing.assert_allclose(pos, pos_ref, atol=TOL)
    np.testing.assert_allclose(R, R_ref, atol=TOL)
    # mj_jacSite columns are dofs; the chain's are its joints (dof_adr maps them).
    np.testing.assert_allclose(jac, jac_ref[:, :, np.asarray(chain.dof_adr)], atol=TOL)
    # ... and every other dof of the model has a zero column for these sites.
    other = np.setdiff1d(np.arange(m.nv), np.asarray(chain.dof_adr))
    assert np.abs(jac_ref[:, :, other]).max(initial=0.0) < TOL


@pytest.mark.parametrize("name", ["panda", "gr1", "odd"])
def test_jacfwd_equals_analytic_jacobian(name):
  m, sites = MODELS[name]
  chain = K.chain_from_model(m, sites)
  q = K.q_from_qpos(chain, jnp.asarray(random_qpos(m, np.random.default_rng(1))))
  jac = K.site_jacobian(chain, q)
  dpos = jax.jacfwd(lambda x: K.fk(chain, x)[0])(q)  # (S, 3, J)
  np.testing.assert_allclose(jac[:, :3], dpos, atol=1e-10)
  # Angular part: dR/dq = skew(w) R, so w = vee(dR R^T).
  R = K.fk(chain, q)[1]
  dR = jax.jacfwd(lambda x: K.fk(chain, x)[1])(q)  # (S, 3, 3, J)
  W = jnp.einsum("sijq,skj->sikq", dR, R)
  w = jnp.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], axis=1)
  np.testing.assert_allclose(jac[:, 3:], w, atol=1e-10)


def test_stack_vmaps_several_embodiments_in_one_call():
  names = ["panda", "aloha", "gr1", "dm_control_jaco", "odd"]
  chains = [K.chain_from_model(*MODELS[n]) for n in names]
  stacked = K.stack(chains)
  nq = stacked.q_valid.shape[-1]
  rng = np.random.default_rng(2)
  qposes = [random_qpos(MODELS[n][0], rng) for n in names]
  qs = jnp.stack([K.pad_q(c, K.q_from_qpos(c, jnp.asarray(qp)), nq) for c, qp in zip(chains, qposes)])
  pos, R, jac = jax.jit(jax.vmap(K.fk_and_jacobian))(stacked, qs)
  for e, (n, c) in enumerate(zip(names, chains)):
    s, j = c.num_sites, c.nq
    pos_ref, R_ref, jac_ref = _mujoco_reference(MODELS[n][0], MODELS[n][1], qposes[e])
    np.testing.assert_allclose(pos[e, :s], pos_ref, atol=TOL)
    np.testing.assert_allclose(R[e, :s], R_ref, atol=TOL)
    np.testing.assert_allclose(jac[e, :s, :, :j], jac_ref[:, :, np.asarray(c.dof_adr)], atol=TOL)
    assert np.all(jac[e, :, :, j:] == 0)  # padded joints have no effect
    assert not np.any(np.asarray(stacked.site_valid)[e, s:])


def test_vmap_over_batch_equals_loop():
  m, sites = MODELS["panda"]
  chain = K.chain_from_model(m, sites)
  rng = np.random.default_rng(3)
  qs = jnp.stack([K.q_from_qpos(chain, jnp.asarray(random_qpos(m, rng))) for _ in range(4)])
  pos_b = jax.jit(jax.vmap(lambda q: K.fk(chain, q)[0]))(qs)
  fk = jax.jit(K.fk)
  for i in range(4):
    np.testing.assert_allclose(pos_b[i], fk(chain, qs[i])[0], atol=1e-12)


def test_refuses_ball_and_free_joints():
  xml = """<mujoco><worldbody><body><joint type="ball"/><geom size=".1"/>
           <site name="s"/></body></worldbody></mujoco>"""
  with pytest.raises(ValueError, match="ball joint.*hinge and slide"):
    K.chain_from_model(mujoco.MjModel.from_xml_string(xml), ["s"])
  odd = mujoco.MjModel.from_xml_string(ODD_XML.replace(
      '<geom size="0.1 0.1 0.1" type="box"/>', '<geom size="0.1 0.1 0.1" type="box"/><site name="on_box"/>'))
  with pytest.raises(ValueError, match="free joint"):
    K.chain_from_model(odd, ["on_box"])


def test_unknown_site_lists_sites():
  m, _ = MODELS["odd"]
  with pytest.raises(KeyError, match="its sites are"):
    K.chain_from_model(m, ["nope"])


def test_wrong_q_shape_is_a_clear_error():
  m, sites = MODELS["odd"]
  chain = K.chain_from_model(m, sites)
  with pytest.raises(ValueError, match=r"q must have shape \(4,\)"):
    K.fk(chain, jnp.zeros((2, 4)))


def test_same_with_and_without_jit():
  m, sites = MODELS["gr1"]
  chain = K.chain_from_model(m, sites)
  q = K.q_from_qpos(chain, jnp.asarray(random_qpos(m, np.random.default_rng(4))))
  a = K.fk_and_jacobian(chain, q)
  b = jax.jit(K.fk_and_jacobian)(chain, q)
  for x, y in zip(a, b):
    np.testing.assert_allclose(x, y, atol=1e-12)
