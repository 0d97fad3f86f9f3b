"""wce_mjx.augment: an image moved by whole pixels is the block moved by the same metres."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wce_mjx import augment, ddpg, render, replay
from wce_mjx.config import CameraConfig, DDPGConfig, EnvConfig, NetworkConfig
from wce_mjx.env import GraspEnv
from wce_mjx.networks import make_networks
from wce_mjx.replay import Transition
from wce_mjx.task import GraspTask

from .conftest import tiny_cfg
from .pendulum import PendulumTask

ENV = EnvConfig(camera=CameraConfig(image_size=32, fovy_deg=24.0))  # the CPU check's camera


@pytest.fixture(scope="module")
def env():
    return GraspEnv(ENV)


def test_pixel_size_and_table_pixel():
    assert ENV.camera.pixel_m == pytest.approx(2 * np.tan(np.radians(12)) / 32)
    px = augment.table_pixel(ENV.camera)
    assert px.dtype == np.uint8 and px[3] == 0 and px[0] == px[1] == px[2] > 0
    out = render.render_boxes(jnp.zeros((1, 3)), jnp.eye(3)[None], jnp.full((1, 3), 0.01),
                              jnp.zeros((1,), bool), ENV.camera)  # an empty table
    empty = np.asarray(render.observation(out["rgb"], out["depth"], ENV.camera))
    np.testing.assert_array_equal(empty, np.broadcast_to(px, empty.shape))


@pytest.mark.parametrize("shift", [(3, -2), (-4, 5), (0, 0)])
def test_shifted_image_is_the_block_moved_by_the_metric_offset(env, shift):
    """Rendering the block moved by (dc, -dr) pixels' metres gives the shifted image (the
    footprint's pixels agree but for a few at its rim: block tops are 5 cm above the plane
    the offset is exact for); the action moves by the same offset."""
    pose = jnp.array([0.02, -0.03, 0.4])
    state = env.reset(jax.random.PRNGKey(0), 3, pose)  # block 3 of the catalog
    p = ENV.camera.pixel_m
    moved = env.reset(jax.random.PRNGKey(0), 3,
                      pose + jnp.array([shift[1] * p, -shift[0] * p, 0.0]))
    obs = env.observe(state)[None]
    want = env.observe(moved)
    sh = jnp.array([shift], jnp.int32)
    got = augment.shift_images(obs, sh, 5, augment.table_pixel(ENV.camera))[0]
    a, b = np.asarray(got[..., 3]) > 0, np.asarray(want[..., 3]) > 0
    iou = (a & b).sum() / (a | b).sum()
    assert iou > 0.85, iou
    if shift != (0, 0):  # the unshifted image is farther from the moved block's
        a0 = np.asarray(obs[0, ..., 3]) > 0
        assert (a0 & b).sum() / (a0 | b).sum() < iou
    act = jnp.array([[0.1, -0.2, 0.5]])
    out = augment.shift_actions(act, sh, ENV)
    np.testing.assert_allclose(out[0], [0.1 + shift[1] * p / 0.15, -0.2 - shift[0] * p / 0.15,
                                        0.5], rtol=1e-6)


def test_shift_images_fills_with_the_table(env):
    obs = env.observe(env.reset(jax.random.PRNGKey(1), 5))[None]
    fill = augment.table_pixel(ENV.camera)
    got = augment.shift_images(obs, jnp.array([[2, -3]], jnp.int32), 3, fill)[0]
    np.testing.assert_array_equal(got[:2], np.broadcast_to(fill, (2, 32, 4)))  # rows uncovered
    np.testing.assert_array_equal(got[:, -3:], np.broadcast_to(fill, (32, 3, 4)))
    np.testing.assert_array_equal(got[2:, :-3], obs[0, :-2, 3:])
    same = augment.shift_images(obs, jnp.zeros((1, 2), jnp.int32), 3, fill)
    np.testing.assert_array_equal(same, obs)


def test_random_shifts_keep_block_and_action_inside(env):
    task = GraspTask(env)
    carry = task.reset(jax.random.PRNGKey(2), 64)
    obs = task.observe(carry)
    action = jax.random.uniform(jax.random.PRNGKey(3), (64, 3), minval=-1, maxval=1)
    p = ENV.camera.pixel_m
    seen = set()
    for i in range(8):
        sh = augment.random_shifts(jax.random.PRNGKey(10 + i), obs, action, 5, ENV)
        assert sh.dtype == jnp.int32 and int(jnp.max(jnp.abs(sh))) <= 5
        moved = np.asarray(carry.pose[:, :2]) + np.stack([sh[:, 1] * p, -sh[:, 0] * p], -1)
        # the centroid is read on the table plane: allow its error of a few mm
        assert np.all(np.abs(moved) <= 0.15 + 0.012)
        a = np.asarray(augment.shift_actions(action, sh, ENV))
        assert np.all(np.abs(a[:, :2]) <= 1 + 1e-6)
        seen |= {tuple(x) for x in np.asarray(sh)}
    assert len(seen) > 40  # spread over the allowed shifts, not stuck at 0
    free = augment.random_shifts(jax.random.PRNGKey(4), obs, action, 5, ENV, keep_action=False)
    a = np.asarray(augment.shift_actions(action, free, ENV))
    assert np.any(np.abs(a[:, :2]) > 1)  # without keep_action the action may leave the box
    empty = jnp.broadcast_to(augment.table_pixel(ENV.camera), (2, 32, 32, 4))  # no block
    np.testing.assert_array_equal(augment.random_shifts(jax.random.PRNGKey(5), empty,
                                                        action[:2], 5, ENV), 0)


def _agent_and_replay(tr, task, key, n=32):
    """Fresh networks (as `Trainer.init` makes them) and a replay of n rendered placements
    with uniform actions and coin-flip rewards: the update runs without a simulated grasp."""
    k_net, k_reset, k_a, k_r = jax.random.split(key, 4)
    actor, critic = tr.nets.init(k_net)
    agent = ddpg.AgentState(actor=actor, critic=critic, target_actor=actor,
                            target_critic=critic, actor_opt=tr.actor_tx.init(actor),
                            critic_opt=tr.critic_tx.init(critic))
    obs = task.observe(task.reset(k_reset, n))
    batch = Transition(obs=obs, action=jax.random.uniform(k_a, (n, 3), minval=-1.0, maxval=1.0),
                       reward=jax.random.bernoulli(k_r, 0.5, (n,)).astype(jnp.float32),
                       discount=jnp.zeros(n))
    example = jax.tree_util.tree_map(lambda x: x[0], batch)
    return agent, replay.add(replay.init(example, 2 * n), batch)


def test_trainer_update_with_shifts_and_bad_settings():
    cfg = tiny_cfg()
    task = GraspTask(GraspEnv(cfg.env))
    nets = make_networks(cfg.net, task.obs_shape, 3, "probability", cfg.env)
    p = cfg.env.camera.pixel_m
    dcfg = dataclasses.replace(cfg.ddpg, actor_shift_m=3 * p, critic_shift_m=2 * p)
    tr = ddpg.make_trainer(dcfg, nets, task)
    start, buf = _agent_and_replay(tr, task, jax.random.PRNGKey(0))
    agent, _, m = jax.jit(tr.update)(start, buf, jax.random.PRNGKey(1), jnp.int32(0))
    assert np.isfinite(float(m["critic_loss"])) and np.isfinite(float(m["actor_loss"]))
    plain = ddpg.make_trainer(dataclasses.replace(cfg.ddpg, actor_shift_m=0.0), nets, task)
    agent0, _, _ = jax.jit(plain.update)(start, buf, jax.random.PRNGKey(1), jnp.int32(0))
    diff = jax.tree_util.tree_map(lambda a, b: float(jnp.max(jnp.abs(a - b))), agent.actor,
                                  agent0.actor)
    assert max(jax.tree_util.tree_leaves(diff)) > 0  # the shifts changed the actor's update
    with pytest.raises(ValueError, match="augment"):
        pt = PendulumTask()
        pn = make_networks(NetworkConfig(critic="paper"), pt.obs_shape, pt.action_dim,
                           pt.critic_output)
        ddpg.make_trainer(DDPGConfig(actor_shift_m=0.01, num_envs=4, buffer_size=64, prefill=8,
                                     batch_size=8), pn, pt)
    with pytest.raises(ValueError, match="critic_shift_m"):
        DDPGConfig(critic_shift_m=-0.01).validate()
    with pytest.raises(ValueError, match="half a pixel"):  # would shift nothing
        dataclasses.replace(cfg, ddpg=dataclasses.replace(cfg.ddpg, actor_shift_m=0.4 * p)
                            ).validate()


def test_actor_strides_set_the_trunk_map():
    cfg = tiny_cfg()
    for strides, feats in (((), 2 * 2 * 32), ((2, 2, 1, 1), 8 * 8 * 32)):
        net = dataclasses.replace(cfg.net, actor_strides=strides)
        nets = make_networks(net, (32, 32, 4), 3, "probability", cfg.env)
        actor, _ = nets.init(jax.random.PRNGKey(0))
        assert actor["head"]["params"]["Dense_0"]["kernel"].shape[0] == feats
    with pytest.raises(ValueError, match="actor_strides"):
        NetworkConfig(actor_strides=(2, 2)).validate()
    with pytest.raises(ValueError, match="actor_strides"):
        NetworkConfig(actor="spatial", actor_strides=(2, 2, 1, 1)).validate()
