"""Results do not depend on the device count: 1 vs 4 (emulated) CPU devices.

`test_on_four_cpu_devices` re-runs this file in a subprocess with
XLA_FLAGS=--xla_force_host_platform_device_count=4 (the flag must be set before JAX starts);
the other tests run only there.
"""

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wce_mjx import ddpg, runs, sharding, train
from wce_mjx.config import NetworkConfig
from wce_mjx.networks import make_networks

from .test_ddpg import SMALL, TINY, SpotTask

FOUR = jax.device_count() >= 4
needs4 = pytest.mark.skipif(not FOUR, reason="runs in the 4-device subprocess")


@pytest.mark.skipif(FOUR, reason="this is the launcher")
def test_on_four_cpu_devices():
    flags = os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4"
    env = dict(os.environ, XLA_FLAGS=flags.strip(), JAX_PLATFORMS="cpu")
    root = Path(__file__).resolve().parents[1]
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                        str(Path(__file__))], cwd=root, env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    last = r.stdout.strip().splitlines()[-1]
    assert "7 passed" in last, last  # every 4-device test ran (none skipped)


def _close(a, b, tol=1e-5):
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b), strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=tol, atol=tol)


@needs4
def test_sharded_train_chunk_equals_one_device():
    task = SpotTask()
    tr = ddpg.make_trainer(SMALL, make_networks(TINY, task.obs_shape, 3), task)
    keys = jnp.stack([jax.random.PRNGKey(s) for s in range(4)])
    run = jax.jit(jax.vmap(lambda k: tr.chunk(tr.init(k), 3)[0]))
    one = run(keys)
    mesh = sharding.make_mesh(4)
    four = run(sharding.shard_batch(keys, mesh))
    assert len(four.agent.actor["head"]["params"]["Dense_0"]["kernel"].sharding.device_set) == 4
    _close(one.agent, four.agent)
    np.testing.assert_array_equal(np.asarray(one.replay.data.reward),
                                  np.asarray(four.replay.data.reward))


@needs4
def test_run_phase_with_mesh_checkpoints_and_resumes(tmp_path):
    task = SpotTask()
    tr = ddpg.make_trainer(SMALL, make_networks(TINY, task.obs_shape, 3), task)
    rounds = 16 // SMALL.num_envs
    phase = train.Phase("ddpg", 64, jax.jit(jax.vmap(tr.init)),
                        jax.jit(jax.vmap(lambda s: tr.chunk(s, rounds)), donate_argnums=0),
                        ("critic_loss",))
    from .conftest import tiny_cfg

    cfg = tiny_cfg(seeds=4)
    mesh = sharding.make_mesh(4)
    ref, _ = train.run_phase(phase, cfg, tmp_path / "a", runs.Logger(tmp_path), train._Interrupt())
    (tmp_path / "b").mkdir()
    train.run_phase(phase, cfg, tmp_path / "b", runs.Logger(tmp_path / "b"), train._Interrupt(),
                    max_chunks=3, mesh=mesh)  # stops at 48 with the checkpoint at 32
    got, _ = train.run_phase(phase, cfg, tmp_path / "b", runs.Logger(tmp_path / "b"),
                             train._Interrupt(), mesh=mesh)
    assert len(got.agent.critic["trunk"]["params"]["Conv_0"]["kernel"].sharding.device_set) == 4
    _close(ref.agent, got.agent)


@needs4
def test_sharded_search_equals_one_device():
    from wce_mjx import search

    nets = make_networks(NetworkConfig(channels=(4, 4), kernels=(3, 3), hidden=(16, 8),
                                       critic="paper"),
                         (16, 16, 4), 3)
    _, critic = nets.init(jax.random.PRNGKey(0))
    obs = jax.random.randint(jax.random.PRNGKey(1), (8, 16, 16, 4), 0, 256).astype(jnp.uint8)
    init = jax.random.uniform(jax.random.PRNGKey(2), (8, 3), minval=-1, maxval=1)
    key = jax.random.PRNGKey(3)
    a1, q1 = search.search_critic(nets, critic, obs, init, key, search.DEFAULT)
    mesh = sharding.make_mesh(4)
    o4, i4 = sharding.shard_batch((obs, init), mesh)
    a4, q4 = search.search_critic(nets, critic, o4, i4, key, search.DEFAULT)
    assert len(a4.sharding.device_set) == 4
    np.testing.assert_allclose(np.asarray(a1), np.asarray(a4), atol=1e-5)
    np.testing.assert_allclose(np.asarray(q1), np.asarray(q4), atol=1e-5)


@needs4
def test_sharded_evaluation_equals_one_device(tmp_path):
    from wce_mjx import blocks, evaluate
    from wce_mjx.config import CameraConfig, EnvConfig, EvalConfig
    from wce_mjx.env import GraspEnv

    catalog = json.loads(blocks.ASSET.read_text())
    small = tmp_path / "set.json"  # cube, I2, L3: a smaller MJX world than the catalog's,
    small.write_text(json.dumps({**catalog, "blocks": catalog["blocks"][:3]}))  # same code
    env = GraspEnv(EnvConfig(objects=str(small), camera=CameraConfig(image_size=16)))
    nets = make_networks(NetworkConfig(channels=(4, 4), kernels=(3, 3), hidden=(16, 8),
                                       critic="paper"),
                         (16, 16, 4), 3)
    actor, critic = jax.vmap(nets.init)(jnp.stack([jax.random.PRNGKey(s) for s in (0, 1)]))
    params = {"actor": actor, "critic": critic, "sl": actor}
    # 2 seeds x 3 blocks = 6 episodes: padding + several chunks; chunks of 4 (a multiple of
    # 4) give one and four devices the same shapes
    cfg = EvalConfig(episodes=1, search_chunk=4, grasp_chunk=4)
    one = evaluate.evaluate(env, nets, params, cfg, ("DDPG-WCE",), False, devices=1)
    four = evaluate.evaluate(env, nets, params, cfg, ("DDPG-WCE",), False, devices=4)
    np.testing.assert_array_equal(one["DDPG-WCE"], four["DDPG-WCE"])


@needs4
def test_device_count_validation():
    assert sharding.resolve_devices(None, 6) == 3
    assert sharding.resolve_devices(None, 8) == 4
    assert sharding.resolve_devices(None) == 4
    with pytest.raises(ValueError, match="multiple of devices"):
        sharding.resolve_devices(4, 6)
    with pytest.raises(ValueError, match="devices present"):
        sharding.resolve_devices(5, 10)


def test_single_device_needs_no_mesh():
    assert sharding.mesh_for(1, 5) is None
    assert dataclasses.is_dataclass(train.Phase)


@needs4
def test_sharded_native_grasps_equal_one_device():
    """impl="native" under auto-sharding: the host callback runs once with the whole batch
    gathered (physics/native.py), and every world's outcome equals the one-device run's. The
    32 worlds' controls (172 KB) are over the 100 KiB at which jax.pure_callback's operand
    copy deadlocks on several CPU devices (why physics/native.py has its own host call)."""
    from wce_mjx import env as E
    from wce_mjx.config import EnvConfig

    from .test_env import _build_cases

    env = E.GraspEnv(EnvConfig(impl="native"))
    cases = _build_cases()[:32]
    states = E.State(block_id=jnp.array([c[1] for c in cases], jnp.int32),
                     pose=jnp.asarray(np.stack([c[2] for c in cases])))
    actions = jnp.asarray(np.stack([c[3] for c in cases]))
    r1, i1 = E.batch_grasp(env, states, actions)
    mesh = sharding.make_mesh(4)
    r4, i4 = E.batch_grasp(env, *sharding.shard_batch((states, actions), mesh))
    assert len(r4.sharding.device_set) == 4
    np.testing.assert_array_equal(np.asarray(r1), np.asarray(r4))
    np.testing.assert_array_equal(np.asarray(i1["lift"]), np.asarray(i4["lift"]))
    assert float(np.asarray(r1).mean()) > 0.5  # the predefined grasps lift
