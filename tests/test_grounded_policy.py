"""The grounded policy: conv backbone masks and FiLM, no proprio shortcut by default, grounding labels."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ucag_jax.data import grounding
from ucag_jax.policy import backbone as backbone_lib
from ucag_jax.policy import model
from ucag_jax.policy import nn

import _policy_util as U


def _outputs(params, cfg, batch):
  return jax.jit(lambda p, b: model.policy_apply(p, b, cfg, stage=3))(params, U.as_jax(batch))


@pytest.fixture(scope="module")
def conv():
  cfg = U.tiny_cfg()
  assert cfg.backbone == "conv" and not cfg.use_proprio
  return cfg, model.init_policy(jax.random.PRNGKey(3), cfg)


def test_spatial_softmax_finds_the_peak():
  """A single bright pixel gives its own centre as the expected position (sharp temperature)."""
  f = np.zeros((1, 8, 8, 2), np.float32)
  f[0, 2, 5, 0] = 1.0  # row 2, column 5
  f[0, 7, 0, 1] = 1.0
  xy, att = nn.spatial_softmax(jnp.asarray(f), jnp.full((2,), np.log(200.0)))
  np.testing.assert_allclose(np.asarray(xy[0, 0]), [(5.5 / 8) * 2 - 1, (2.5 / 8) * 2 - 1], atol=1e-3)
  np.testing.assert_allclose(np.asarray(xy[0, 1]), [(0.5 / 8) * 2 - 1, (7.5 / 8) * 2 - 1], atol=1e-3)
  np.testing.assert_allclose(np.asarray(att).sum((1, 2)), 1.0, rtol=1e-5)


def test_groupnorm_by_numpy():
  x = np.random.default_rng(0).normal(size=(2, 4, 4, 8)).astype(np.float32)
  p = {"scale": jnp.ones(8), "bias": jnp.zeros(8)}
  y = np.asarray(nn.groupnorm_apply(p, jnp.asarray(x), 2))
  g = x.reshape(2, 4, 4, 2, 4)
  want = ((g - g.mean((1, 2, 4), keepdims=True)) / np.sqrt(g.var((1, 2, 4), keepdims=True) + 1e-5)).reshape(x.shape)
  np.testing.assert_allclose(y, want, atol=1e-5)


def test_masked_view_changes_nothing(conv):
  """Sample 1's second view is masked: any pixels there leave every output unchanged."""
  cfg, params = conv
  b0 = U.random_batch()
  rgb = b0.rgb.copy()
  rgb[1, 1] = 255 - rgb[1, 1]
  o0, o1 = _outputs(params, cfg, b0), _outputs(params, cfg, b0.replace(rgb=rgb))
  for k in ("g_pred", "cmd_pred", "ground_pred"):
    np.testing.assert_array_equal(np.asarray(o0[k])[1], np.asarray(o1[k])[1], err_msg=k)
  # ... while a valid view's pixels do matter.
  rgb[0, 0] = 255 - rgb[0, 0]
  o2 = _outputs(params, cfg, b0.replace(rgb=rgb))
  assert np.abs(np.asarray(o2["g_pred"])[0] - np.asarray(o0["g_pred"])[0]).max() > 1e-6


def test_film_instruction_changes_the_output(conv):
  cfg, params = conv
  b0 = U.random_batch()
  text = b0.text.copy()
  text[0, :5] = np.frombuffer(b"green", np.uint8)
  o0, o1 = _outputs(params, cfg, b0), _outputs(params, cfg, b0.replace(text=text))
  for k in ("g_pred", "ground_pred"):
    assert np.abs(np.asarray(o1[k])[0] - np.asarray(o0[k])[0]).max() > 1e-6, k
  # The feature maps themselves are modulated (FiLM), not only the fused vector.
  obs = backbone_lib.observation(U.as_jax(b0))
  f0 = backbone_lib.conv_apply(params["backbone"], cfg, obs)
  f1 = backbone_lib.conv_apply(params["backbone"], cfg, obs._replace(text=jnp.asarray(text)))
  assert np.abs(np.asarray(f1.hidden[0, :cfg.n_keypoints]) - np.asarray(f0.hidden[0, :cfg.n_keypoints])).max() > 1e-6
  # Bytes outside the text mask do not.
  text2 = b0.text.copy()
  text2[0, 20:] = 77  # sample 0 has 12 valid bytes
  o2 = _outputs(params, cfg, b0.replace(text=text2))
  np.testing.assert_array_equal(np.asarray(o2["g_pred"]), np.asarray(o0["g_pred"]))


@pytest.mark.parametrize("backbone", ["conv", pytest.param("vit", marks=pytest.mark.slow)])
def test_no_proprio_reaches_the_motion_head_by_default(backbone):
  """d g_pred / d proprio is exactly zero by default, and nonzero with use_proprio=True."""
  batch = U.as_jax(U.random_batch())

  def grad_norm(cfg):
    params = model.init_policy(jax.random.PRNGKey(1), cfg)

    def f(proprio):
      return model.policy_apply(params, batch.replace(proprio=proprio), cfg, stage=1)["g_pred"].sum()

    return float(jnp.abs(jax.grad(f)(batch.proprio)).max())

  assert grad_norm(U.tiny_cfg(backbone=backbone)) == 0.0
  assert grad_norm(U.tiny_cfg(backbone=backbone, use_proprio=True)) > 0.0


# the ViT variant runs in `make test-slow` (the gate sits before the motion head, the same code for both)
@pytest.mark.parametrize("backbone", ["conv", pytest.param("vit", marks=pytest.mark.slow)])
def test_proprio_blocks_let_only_those_slots_through(backbone):
  """With proprio_blocks=hands, d g_pred / d proprio is zero on every other slot, nonzero on a hand slot."""
  from ucag_jax import layout
  batch = U.as_jax(U.random_batch())
  hands = layout.command_block_mask(("left_hand", "right_hand"))
  batch = batch.replace(proprio_mask=jnp.ones_like(batch.proprio_mask))
  cfg = U.tiny_cfg(backbone=backbone, use_proprio=True, proprio_blocks=("left_hand", "right_hand"))
  params = model.init_policy(jax.random.PRNGKey(1), cfg)
  f = lambda p: model.policy_apply(params, batch.replace(proprio=p), cfg, stage=1)["g_pred"].sum()  # noqa: E731
  g = np.abs(np.asarray(jax.grad(f)(batch.proprio)))
  assert g[:, ~hands].max() == 0.0
  assert g[:, hands].max() > 0.0
  with pytest.raises(ValueError, match="unknown command block"):
    U.tiny_cfg(use_proprio=True, proprio_blocks=("gripper",))
  with pytest.raises(ValueError, match="needs use_proprio"):
    U.tiny_cfg(proprio_blocks=("left_hand",))


def test_proprio_dropout_drops_whole_samples():
  cfg = U.tiny_cfg(use_proprio=True, proprio_dropout=1.0)
  params = model.init_policy(jax.random.PRNGKey(1), cfg)
  b = U.as_jax(U.random_batch())
  f = lambda p: model.policy_apply(params, b.replace(proprio=p), cfg, stage=1, train=True,  # noqa: E731
                                   key=jax.random.PRNGKey(0))["g_pred"].sum()
  assert float(jnp.abs(jax.grad(f)(b.proprio)).max()) == 0.0


@functools.lru_cache(maxsize=None)
def _env(task: str = "pick_cube", S: int = 64):
  from ucag_jax.sim import envs, tasks as tasks_lib
  return envs.Env("panda", tasks_lib.get_task(task), backend="c", image_size=S)


@pytest.fixture(scope="module")
def small_set():
  return grounding.render_set("panda", 6, tasks=["stack_cubes"], image_size=64, cache_dir=None,
                              verbose=False, seed_base=grounding.HELDOUT_SEED_BASE + 123)


def test_grounding_labels_are_the_named_objects_pixels(small_set):
  """At each label's pixel, a geom-id render of the same state shows the named object."""
  from ucag_jax import experts
  gs = small_set
  S = 64
  for j, name in enumerate(gs.tasks):
    env = _env(name)
    rows = np.flatnonzero(gs.task_index == j)
    state = env.reset_batch(experts.seed_keys(gs.seed[rows]), start_noise_rad=0.3)
    obs = env.observe(state)
    assert gs.rgb.shape[1] == 1  # the front view only
    np.testing.assert_array_equal(np.asarray(obs.rgb)[:, 0], gs.rgb[rows, 0])  # same seeds, same renders
    from ucag_jax.data import views
    rnd = views.scene_renderer("panda", S)
    ids = rnd.geom_ids(np.asarray(state.qpos), np.asarray(obs.T_world_cam)[:, 0], np.asarray(obs.K)[:, 0])
    m = env.model
    for r, i in enumerate(rows):
      assert gs.target_mask[i, 0]
      u, v = np.floor(gs.target_px[i, 0] * S).astype(int)
      gid = ids[r, v, u]
      body = m.body(m.geom_bodyid[gid]).name
      named = env.scene.objects[gs.named_index[i]]
      assert body == named, (name, i, body, named)
      # ... and the camera-frame label projects onto that pixel.
      Kc = np.asarray(obs.K)[r, 0]
      p = gs.target_cam[i, 0]
      np.testing.assert_allclose(Kc[:2, :2] @ (p[:2] / p[2]) + Kc[:2, 2], gs.target_px[i, 0] * S, atol=1e-3)
      assert gs.named_index[i] == env.scene.objects.index(
          env.task.named_objects(np.asarray(state.task.choice)[r])[0])


def test_ground_loader_and_score(small_set, tmp_path):
  gs = small_set
  path = str(tmp_path / "set.npz")
  grounding.save_set(path, gs)
  back = grounding.load_set(path)
  np.testing.assert_array_equal(back.rgb, gs.rgb)
  assert back.instructions == gs.instructions and back.tasks == gs.tasks
  ld = grounding.GroundLoader([gs], batch_size=5, seed=2, shift_px=2)
  b1, b2 = ld.batch(4), ld.batch(4)
  jax.tree.map(np.testing.assert_array_equal, b1, b2)  # pure in (seed, step)
  assert b1.rgb.shape == (5, 2, 64, 64, 3) and b1.target_px.shape == (5, 2, 2)
  assert b1.view_mask[:, 0].all() and not b1.view_mask[:, 1].any()  # a 1-view set fills slot 0
  # A perfect prediction scores 0 error and 100 % right object.
  s = grounding.score(gs.objects_cam[np.arange(len(gs)), gs.named_index], gs)
  assert s["err_m_mean"] == 0.0 and s["right_object"] == 1.0 and s["within_2cm"] == 1.0


def _reset_episode(seed=5, T=10, S=64):
  """A T-frame episode of one real reset state (panda stack_cubes), with its named object."""
  from ucag_jax import experts
  from ucag_jax.data import schema
  env = _env("stack_cubes", S)
  state = env.reset_batch(experts.seed_keys([seed]))
  o = env.observe(state)
  rep = lambda x: np.repeat(np.asarray(x)[:1], T, axis=0)  # noqa: E731
  named = env.task.named_objects(np.asarray(state.task.choice)[0])
  meta = schema.EpisodeMeta(embodiment="panda", domain="single_arm", task="stack_cubes", instruction="stack them",
                            image_size=S, named_objects=named)
  ep = schema.Episode(
      meta=meta, proprio=rep(o.proprio).astype(np.float32), proprio_mask=np.asarray(o.proprio_mask)[0],
      command=rep(o.proprio).astype(np.float32), command_mask=np.asarray(env.robot.command_mask, bool),
      p0_world=rep(o.p0_world).astype(np.float32), p1_world=rep(o.p1_world).astype(np.float32),
      R_world=rep(o.R_world).astype(np.float32), gripper=rep(o.gripper).astype(np.float32),
      arm_valid=np.array([True, False]), channel_valid=np.ones((T, 2, 3), bool),
      T_world_cam=rep(o.T_world_cam).astype(np.float32), T_base_cam=rep(o.T_base_cam).astype(np.float32),
      base_valid=np.array(True), K=rep(o.K).astype(np.float32), view_valid=np.ones((T, 2), bool),
      J=rep(o.J).astype(np.float32), J_valid=np.array(True), frame_valid=np.ones(T, bool),
      rgb=rep(o.rgb).astype(np.uint8), qpos=rep(state.qpos).astype(np.float64),
      mocap_pos=np.zeros((T, 0, 3)), mocap_quat=np.zeros((T, 0, 4)))
  return env, state, schema.validate_episode(ep)


def test_loader_targets_are_the_named_objects_pixels():
  from ucag_jax.data import loader, views
  env, state, ep = _reset_episode()
  S = 64
  plain = dict(view_aug_prob=0.0, shift_px=0, decision_prob=0.0, colour_jitter=0.0, paraphrase_prob=0.0)
  cfg = loader.LoaderConfig(batch_size=2, n_views=2, image_size=S, min_length=2, **plain)
  ld = loader.Loader(loader.index_episodes([ep], cfg), cfg)
  b = ld.make_batch([(ep, 3)], np.random.default_rng(0))
  assert b.target_mask[0, 0] and not b.target_mask[1].any()  # sample 1 is padding
  ids = views.scene_renderer("panda", S).geom_ids(ep.qpos[3:4], ep.T_world_cam[3:4, 0], ep.K[3:4, 0])
  u, v = np.floor(b.target_px[0, 0] * S).astype(int)
  m = env.model
  assert m.body(m.geom_bodyid[ids[0, v, u]]).name == ep.meta.named_objects[0]
  # A random shift moves the image and the label together.
  cfg2 = loader.LoaderConfig(batch_size=1, n_views=2, image_size=S, min_length=2, **{**plain, "shift_px": 3})
  ld2 = loader.Loader(loader.index_episodes([ep], cfg2), cfg2)
  for seed in range(4):
    b2 = ld2.make_batch([(ep, 3)], np.random.default_rng(seed))
    d = np.round((b2.target_px[0, 0] - b.target_px[0, 0]) * S).astype(int)
    assert np.abs(d).max() <= 3
    u2, v2 = np.floor(b2.target_px[0, 0] * S).astype(int)
    np.testing.assert_array_equal(b2.rgb[0, 0, v2, u2], b.rgb[0, 0, v, u])
    np.testing.assert_allclose(b2.target_cam, b.target_cam[:1])  # 3-D labels stay
    np.testing.assert_array_equal(np.round((b2.goal_px[0, 0] - b.goal_px[0, 0]) * S).astype(int), d)


def test_loader_goal_is_the_second_named_objects_pixels():
  """stack_cubes names two cubes: ``goal_*`` is the lower one (named_objects[1]); one-object
  tasks have no goal."""
  import dataclasses
  from ucag_jax.data import loader, views
  env, state, ep = _reset_episode()
  S = 64
  cfg = loader.LoaderConfig(batch_size=1, n_views=2, image_size=S, min_length=2, view_aug_prob=0.0, shift_px=0,
                            decision_prob=0.0, colour_jitter=0.0, paraphrase_prob=0.0)
  b = loader.Loader(loader.index_episodes([ep], cfg), cfg).make_batch([(ep, 3)], np.random.default_rng(0))
  assert len(ep.meta.named_objects) == 2 and b.goal_mask[0, 0]
  ids = views.scene_renderer("panda", S).geom_ids(ep.qpos[3:4], ep.T_world_cam[3:4, 0], ep.K[3:4, 0])
  u, v = np.floor(b.goal_px[0, 0] * S).astype(int)
  m = env.model
  assert m.body(m.geom_bodyid[ids[0, v, u]]).name == ep.meta.named_objects[1]
  assert np.linalg.norm(b.goal_cam[0, 0] - b.target_cam[0, 0]) > 0.03  # two different cubes
  one = dataclasses.replace(ep, meta=dataclasses.replace(ep.meta, named_objects=ep.meta.named_objects[:1]))
  b1 = loader.Loader(loader.index_episodes([one], cfg), cfg).make_batch([(one, 3)], np.random.default_rng(0))
  assert b1.target_mask[0, 0] and not b1.goal_mask.any() and not b1.goal_px.any()


def test_decision_frames_are_drawn_and_weighted():
  from ucag_jax.data import loader
  _, _, ep = _reset_episode(T=40)
  cfg = loader.LoaderConfig(batch_size=64, n_views=2, image_size=64, min_length=2, view_aug_prob=0.0,
                            decision_frames=5, decision_prob=0.5, decision_weight=3.0)
  ld = loader.Loader(loader.index_episodes([ep], cfg), cfg)
  picks = ld.draw(np.random.default_rng(0), 4000)
  early = np.mean([t < 5 for _, t in picks])
  assert 0.5 < early < 0.6  # 0.5 + 0.5 * 5/40 = 0.5625
  b = ld.batch(0)
  assert set(np.unique(b.weight)) <= {1.0, 3.0} and (b.weight == 3.0).any()
