"""The supervised baseline: targets, symmetries and the nearest-grasp loss."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wce_mjx import blocks, sl


def test_grasp_table_includes_block_symmetries():
    objects = blocks.paper()
    table, valid = sl.grasp_table(objects)
    assert table.shape[0] == len(objects.ids) == 18 and valid.any(axis=1).all()
    by_name = {b.name: objects.index(b.id) for b in objects.blocks}
    # I3's off-centre grasp at +2.5 cm has its mirror image at -2.5 cm (the block's half turn)
    xs = sorted(round(float(x), 4) for x in table[by_name["I3"], valid[by_name["I3"]], 0])
    assert -0.025 in xs and 0.025 in xs and 0.0 in xs
    # every target of every block is one of its own grasps under a symmetry: same count of
    # distinct grasps as the catalog lists at most times the 8 planar symmetries
    for b in objects.blocks:
        n = int(valid[objects.index(b.id)].sum())
        assert len(b.grasps) <= n <= 8 * len(b.grasps)


def test_world_targets_move_with_the_block():
    grasps = jnp.array([[0.05, 0.0, 0.0]])
    pose = jnp.array([0.1, -0.05, math.pi / 2])
    a = sl.world_targets(pose, grasps, 0.15)
    np.testing.assert_allclose(np.asarray(a[0, :2]) * 0.15, [0.1, 0.0], atol=1e-6)
    np.testing.assert_allclose(float(a[0, 2]), 1.0 - 2.0, atol=1e-6)  # pi/2 wraps to -pi/2


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=3, max_size=3),
       st.lists(st.floats(-0.9, 0.9), min_size=6, max_size=6))
def test_loss_is_symmetric_under_a_half_turn(a, t):
    a = jnp.asarray(a, jnp.float32)
    targets = jnp.asarray(t, jnp.float32).reshape(2, 3)
    valid = jnp.array([True, True])
    l0 = float(sl.nearest_grasp_loss(a, targets, valid))
    for turn in (2.0, -2.0):  # yaw +- pi: 2 in action units (a2 = yaw / (pi / 2))
        turned = a.at[2].add(turn)
        assert float(sl.nearest_grasp_loss(turned, targets, valid)) == pytest.approx(l0, abs=1e-5)
    # and across the wrap: a yaw just below +1 is close to a target just above -1
    near = sl.nearest_grasp_loss(jnp.array([0.0, 0.0, 0.98]), jnp.array([[0.0, 0.0, -0.98]]),
                                 jnp.array([True]))
    assert float(near) == pytest.approx(0.04**2, abs=1e-6)


def test_loss_is_distance_to_the_nearest_valid_target():
    targets = jnp.array([[0.5, 0.5, 0.0], [-0.5, 0.0, 0.9], [0.0, 0.0, 0.0]])
    valid = jnp.array([True, True, False])
    a = jnp.array([-0.4, 0.0, -0.95])  # near target 1 once yaw wraps (0.9 vs -0.95: 0.15)
    assert float(sl.nearest_grasp_loss(a, targets, valid)) == pytest.approx(
        0.1**2 + 0.15**2, abs=1e-5)
    # outside-workspace targets are ignored while an inside one exists
    far = jnp.array([[1.5, 0.0, 0.0], [0.5, 0.5, 0.0]])
    assert float(sl.nearest_grasp_loss(jnp.array([1.0, 0.0, 0.0]), far,
                                       jnp.array([True, True]))) == pytest.approx(0.5, abs=1e-5)


def test_sl_trainer_lowers_its_loss():
    from wce_mjx.config import CameraConfig, EnvConfig, NetworkConfig, SLConfig
    from wce_mjx.env import GraspEnv
    from wce_mjx.networks import make_networks

    env = GraspEnv(EnvConfig(camera=CameraConfig(image_size=16)))
    nets = make_networks(NetworkConfig(channels=(8, 8), kernels=(3, 3), hidden=(32,)),
                         (16, 16, 4), 3, env=env.config)
    tr = sl.make_sl_trainer(SLConfig(iterations=64, batch_size=32, lr=3e-3), nets, env)
    state = tr.init(jax.random.PRNGKey(0))
    run = jax.jit(lambda s: tr.chunk(s, 40))
    state, m0 = run(state)
    state, m1 = run(state)
    assert float(m1["sl_loss"].mean()) < float(m0["sl_loss"][:5].mean())
