"""`EnvConfig.impl = "native"` (physics/native.py): C MuJoCo behind its host callback is
the same simulation as lab.native's `mj_step` loop (bit-identical states), under jit, vmap,
nested vmap, lax.scan and grasp_frames; one host call per batch; bad worlds score 0.

Seconds of simulation (C MuJoCo runs a grasp in a few ms); the compiles are small programs
(the physics is not in them).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from wce_mjx import env as E
from wce_mjx.config import ConfigError, EnvConfig
from wce_mjx.lab import native as nat
from wce_mjx.lab.bench import agree
from wce_mjx.physics import native as phys_native
from wce_mjx.task import GraspTask

from .test_env import _build_cases


@pytest.fixture(scope="module")
def env():
    return E.GraspEnv(EnvConfig(impl="native"))


@pytest.fixture(scope="module")
def novel():
    """The catalog + novel set (polycubes and meshes) on native."""
    return E.GraspEnv(EnvConfig(objects=agree.OBJECTS, impl="native"))


def _states(cases):
    return (E.State(block_id=jnp.array([c[1] for c in cases], jnp.int32),
                    pose=jnp.asarray(np.stack([c[2] for c in cases]))),
            jnp.asarray(np.stack([c[3] for c in cases])))


def _state(states, k):
    return E.State(block_id=states.block_id[k], pose=states.pose[k])


def test_impl_native_is_validated():
    EnvConfig(impl="native").validate()
    with pytest.raises(ConfigError, match=r"env\.impl: must be one of \('jax', 'warp', "
                                          r"'native'\), got 'cuda'"):
        EnvConfig(impl="cuda").validate()
    with pytest.raises(ConfigError, match=r"env\.max_contact_points: C MuJoCo ignores it"):
        EnvConfig(impl="native", max_contact_points=8).validate()
    assert EnvConfig().impl == "jax"


def test_batch_grasp_equals_c_mujoco(env, tmp_path, monkeypatch):
    """test_env's 64 worlds (every predefined grasp, I3 cases, a NaN action, a NaN pose,
    clipped ids) through batch_grasp: rewards identical to lab.native's mj_step loop, lifts to
    float32 rounding; the NaN worlds score 0 with nan set, and leave the others alone."""
    monkeypatch.chdir(tmp_path)  # MuJoCo logs its warning (the NaN pose) to MUJOCO_LOG.TXT
    cases = _build_cases()
    states, actions = _states(cases)
    reward, info = jax.block_until_ready(E.batch_grasp(env, states, actions))
    reward, lift, nan = np.asarray(reward), np.asarray(info["lift"]), np.asarray(info["nan"])
    for k, (tag, _, _, action) in enumerate(cases):
        if tag.startswith("nan"):
            assert reward[k] == 0.0 and nan[k], tag
            continue
        r, i = nat.grasp(env, _state(states, k), action)
        assert reward[k] == r and not nan[k], tag
        assert abs(lift[k] - i["lift"]) <= 1e-6, (tag, lift[k], i["lift"])
    assert nan.sum() == 2
    assert reward[[k for k, c in enumerate(cases) if c[0].startswith("predef")]].min() == 1.0


def _c_loop(m, qpos0, ctrl):
    """qpos after every step and the final qvel of an mj_step loop on a fresh MjData."""
    d = mujoco.MjData(m)
    d.qpos[:] = qpos0
    qs = []
    for c in ctrl:
        d.ctrl[:] = c
        mujoco.mj_step(m, d)
        qs.append(d.qpos.copy())
    return np.array(qs), d.qvel.copy()


def test_rollout_states_are_bit_identical_to_an_mj_step_loop(novel):
    """physics.rollout under jit(vmap) on mixed objects (polycubes and meshes): every step's
    qpos and the final qvel equal the float64 mj_step loop's, cast to float32, bit for bit."""
    states, actions = agree.random_grasps(novel, (1, 9, 14, 25, 26), 6, seed=5)
    eps = jax.vmap(novel._episode)(states, actions)
    r = jax.jit(jax.vmap(novel.physics.rollout))(*eps[:3])
    assert r.qpos.dtype == jnp.float32 and r.qpos.shape == (6, novel.n_steps, 13)
    assert not np.asarray(r.dropped).any()
    for k in range(6):
        m = novel.scene.models[int(eps[0][k])]
        q, v = _c_loop(m, np.asarray(eps[1][k], np.float64), np.asarray(eps[2][k], np.float64))
        np.testing.assert_array_equal(np.asarray(r.qpos[k]), q.astype(np.float32))
        np.testing.assert_array_equal(np.asarray(r.qvel[k]), v.astype(np.float32))


def test_nested_vmap_is_one_host_call_with_the_flat_batch(novel, monkeypatch):
    """vmap(vmap(grasp)) (seeds of worlds, as training maps them) and a vmap with an
    unmapped state equal the flat batch; each compiled call makes one host call with every
    world."""
    calls = []
    simulate = novel.physics.simulate

    def spy(rows, *a, **k):
        calls.append(np.size(rows))
        return simulate(rows, *a, **k)

    monkeypatch.setattr(novel.physics, "simulate", spy)
    states, actions = agree.random_grasps(novel, tuple(range(1, 27)), 12, seed=1)
    flat_r, flat_i = jax.jit(jax.vmap(novel.grasp))(states, actions)
    nest = jax.tree_util.tree_map(lambda x: x.reshape((3, 4) + x.shape[1:]), states)
    r, i = jax.jit(jax.vmap(jax.vmap(novel.grasp)))(nest, actions.reshape(3, 4, 3))
    assert calls == [12, 12]
    np.testing.assert_array_equal(np.asarray(r).ravel(), np.asarray(flat_r))
    np.testing.assert_array_equal(np.asarray(i["lift"]).ravel(), np.asarray(flat_i["lift"]))
    one = _state(states, 2)  # one state, three actions: the state is broadcast to the batch
    r3, i3 = jax.jit(jax.vmap(novel.grasp, in_axes=(None, 0)))(one, actions[:3])
    assert calls[-1] == 3
    for k in range(3):
        ref, ref_i = nat.grasp(novel, one, np.asarray(actions[k]))
        assert float(r3[k]) == ref and abs(float(i3["lift"][k]) - ref_i["lift"]) <= 1e-6
    assert float(novel.grasp(one, actions[2])[0]) == float(flat_r[2])  # unmapped, unjitted


def test_grasp_frames_are_the_poses_each_step_started_from(env):
    """grasp_frames' box poses are C MuJoCo's geom poses of mj_step's forward pass of every
    step (index 0: the initial state), and its outcome is the grasp's."""
    cases = {c[0]: c for c in _build_cases()}
    _, bid, pose, action = cases["i3_narrow_r0"]
    st = E.State(block_id=jnp.int32(bid), pose=jnp.asarray(pose))
    every = 25
    fr = jax.jit(env.grasp_frames, static_argnames="every")(st, jnp.asarray(action), every=every)
    layout = env.scene.layout
    g = [*layout.cubes, *layout.gripper]
    m = env.scene.models[int(env.row(bid))]
    qpos0, ctrl = nat.inputs(env, st, action)
    d = mujoco.MjData(m)
    d.qpos[:] = qpos0
    mujoco.mj_kinematics(m, d)
    xpos, xmat = [d.geom_xpos[g].copy()], [d.geom_xmat[g].copy()]
    for c in ctrl:
        d.ctrl[:] = c
        mujoco.mj_step(m, d)  # its forward pass leaves the poses of the state it started from
        xpos.append(d.geom_xpos[g].copy())
        xmat.append(d.geom_xmat[g].copy())
    xpos, xmat = np.array(xpos)[::every], np.array(xmat)[::every].reshape(-1, len(g), 3, 3)
    assert fr["box_pos"].shape == (1 + env.n_steps // every, 9, 3)
    np.testing.assert_array_equal(np.asarray(fr["box_pos"]), xpos.astype(np.float32))
    np.testing.assert_array_equal(np.asarray(fr["box_mat"]), xmat.astype(np.float32))
    r, _ = nat.grasp(env, st, action)
    assert float(fr["reward"]) == r == 1.0


def test_grasp_task_steps_under_scan_and_seed_vmap(env):
    """GraspTask.step inside jit(vmap over seeds(lax.scan over rounds)), as training collects:
    every round's rewards are C MuJoCo's for the worlds it held."""
    task = GraspTask(env)
    n, rounds = 4, 2

    def collect(key):
        k0, key = jax.random.split(key)
        carry = task.reset(k0, n)

        def body(c, k):
            ka, ks = jax.random.split(k)
            action = jax.random.uniform(ka, (n, 3), minval=-0.3, maxval=0.3)
            nxt, tr = task.step(c, jnp.zeros((n, 1)), action, ks)
            return nxt, (c, action, tr.reward)

        return jax.lax.scan(body, carry, jax.random.split(key, rounds))[1]

    keys = jnp.stack([jax.random.PRNGKey(s) for s in (0, 1)])
    held, actions, rewards = jax.jit(jax.vmap(collect))(keys)
    assert rewards.shape == (2, rounds, n)
    for s in range(2):
        for t in range(rounds):
            for w in range(n):
                st = E.State(block_id=held.block_id[s, t, w], pose=held.pose[s, t, w])
                r, _ = nat.grasp(env, st, np.asarray(actions[s, t, w]))
                assert float(rewards[s, t, w]) == r


def test_a_world_mujoco_stops_is_dropped(novel, tmp_path, monkeypatch):
    """A state MuJoCo warns about (here a NaN position) is reset and stopped by
    mujoco.rollout: flagged dropped, the other worlds of the call untouched."""
    monkeypatch.chdir(tmp_path)  # MuJoCo logs its warning to MUJOCO_LOG.TXT
    ph = novel.physics
    states, actions = agree.random_grasps(novel, (1, 25), 3, seed=2)
    rows, qpos0, ctrl, _ = jax.vmap(novel._episode)(states, actions)
    q0 = np.asarray(qpos0).copy()
    q0[1, 0] = np.nan
    qpos, qvel, dropped = ph.simulate(np.asarray(rows), q0, np.asarray(ctrl))
    assert dropped.tolist() == [False, True, False]
    for k in (0, 2):
        q, _ = _c_loop(novel.scene.models[int(rows[k])], q0[k].astype(np.float64),
                       np.asarray(ctrl[k], np.float64))
        np.testing.assert_array_equal(qpos[k], q.astype(np.float32))


def test_pool_is_built_once_per_physics(novel):
    ph = novel.physics
    assert ph.threads == phys_native.cpu_threads() >= 1
    states, actions = agree.random_grasps(novel, (1,), 2, seed=0)
    jax.block_until_ready(E.batch_grasp(novel, states, actions))
    pool = ph._pool
    jax.block_until_ready(E.batch_grasp(novel, states, actions))
    assert pool is not None and ph._pool is pool and len(ph._datas) == ph.threads
