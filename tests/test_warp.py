"""`--env.impl warp` (MuJoCo Warp through MJX, docs/warp.md): the flag and its missing-extra
error everywhere; where MuJoCo Warp is installed (`pip install -e '.[warp]'`; it runs on a
CPU too), the same physics as native MuJoCo and impl="jax", and a contact pool sized to the
worlds of every call."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wce_mjx import blocks
from wce_mjx import env as E
from wce_mjx.config import CameraConfig, ConfigError, EnvConfig
from wce_mjx.lab.bench import agree

ROOT = Path(__file__).resolve().parents[1]
HAVE_WARP = importlib.util.find_spec("warp") is not None
needs_warp = pytest.mark.skipif(
    not HAVE_WARP, reason="MuJoCo Warp is not installed here (pip install 'wce_mjx[warp]')")
CAM = CameraConfig(image_size=16)


def test_impl_and_its_settings_are_validated():
    with pytest.raises(ConfigError,
                       match=r"env\.impl: must be one of \('jax', 'warp', 'native'\)"):
        EnvConfig(impl="cuda").validate()
    with pytest.raises(ConfigError, match=r"env\.warp_contacts: must be >= 1"):
        EnvConfig(warp_contacts=0).validate()
    with pytest.raises(ConfigError, match=r"env\.max_contact_points: MuJoCo Warp ignores it"):
        EnvConfig(impl="warp", max_contact_points=8).validate()
    with pytest.raises(ConfigError, match=r"env\.warp_graph: must be one of"):
        EnvConfig(warp_graph="cuda").validate()
    assert EnvConfig().impl == "jax"


@needs_warp
@pytest.mark.skipif(jax.default_backend() != "cpu", reason="a GPU runs Warp's graphs")
def test_warp_graph_that_needs_cuda_stops_before_compiling_on_a_cpu():
    with pytest.raises(ConfigError, match=r"env\.warp_graph: 'warp' needs a GPU"):
        E.GraspEnv(EnvConfig(impl="warp", warp_graph="warp", camera=CAM))


@pytest.mark.skipif(HAVE_WARP, reason="checks the error where MuJoCo Warp is missing")
def test_missing_warp_is_one_line_error_naming_the_extra_before_any_compile():
    from wce_mjx.physics import mjx_warp

    for make in (lambda: EnvConfig(impl="warp").validate(),
                 lambda: E.GraspEnv(EnvConfig(impl="warp")),
                 mjx_warp.require):
        with pytest.raises(ConfigError) as e:
            make()
        assert str(e.value) == mjx_warp.MISSING
    assert "\n" not in mjx_warp.MISSING and "wce_mjx[warp]" in mjx_warp.MISSING
    p = subprocess.run([sys.executable, "-m", "wce_mjx.train", "--preset", "smoke",
                        "--env.impl", "warp"], capture_output=True, text=True, cwd=ROOT,
                       timeout=120)
    assert p.returncode == 2, p.stderr
    assert mjx_warp.MISSING in p.stderr and "Traceback" not in p.stderr, p.stderr
    p = subprocess.run([sys.executable, "-m", "wce_mjx.lab.bench.agree", "--grasps", "1"],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert p.returncode == 2 and mjx_warp.MISSING in p.stderr, p.stderr


def test_pooled_data_serves_every_world_of_the_call():
    """mjx_warp.pooled hands core the Data for all worlds of a call (MuJoCo Warp's contact
    pool is one for them all): 1 unmapped, the batch under vmap, the product under nested
    vmaps and under vmap(scan(vmap)); outputs keep the caller's layout. No Warp needed."""
    from wce_mjx.physics import mjx_warp

    sizes = []  # every pool built (a nested vmap traces its inner levels' too)

    def make_data(n):
        sizes.append(n)
        return jnp.zeros((n,), jnp.int32)

    def core(x, y, d0):  # per world: the pool size it was given, and its own input back
        return {"pool": d0.shape[0] + 0 * x, "x": x + y}

    f = mjx_warp.pooled(core, make_data)
    x = jnp.arange(12, dtype=jnp.int32).reshape(2, 3, 2)
    assert int(jax.jit(f)(x[0, 0, 0], 1)["pool"]) == 1
    out = jax.jit(jax.vmap(f, in_axes=(0, None)))(x[0, :, 0], 10)
    assert out["pool"].tolist() == [3] * 3 and out["x"].tolist() == [10, 12, 14]
    out = jax.jit(jax.vmap(jax.vmap(jax.vmap(f, (0, None)), (0, None)), (0, None)))(x, 0)
    assert (np.asarray(out["pool"]) == 12).all()
    np.testing.assert_array_equal(out["x"], x)

    def chunk(xs):  # per seed: a scan over iterations of a vmapped batch
        return jax.lax.scan(lambda c, row: (c, jax.vmap(f, (0, None))(row, 0)), 0, xs)[1]

    out = jax.jit(jax.vmap(chunk))(x)
    assert (np.asarray(out["pool"]) == 4).all()  # 2 seeds x 2 worlds per iteration
    np.testing.assert_array_equal(out["x"], x)
    assert max(sizes) == 12  # no pool larger than the call's worlds


def test_shape_classes_cover_the_set_once():
    env_objects = blocks.load(agree.OBJECTS)
    ids = [i for c in agree.CLASSES.values() for i in c]
    assert sorted(ids) == sorted(env_objects.ids)
    assert set(agree.CLASSES["mesh"]) == {b.id for b in env_objects.blocks if b.is_mesh}


@pytest.fixture(scope="module")
def warp_env() -> E.GraspEnv:
    return E.GraspEnv(EnvConfig(objects=agree.OBJECTS, impl="warp", camera=CAM))


@needs_warp
def test_warp_outcomes_agree_with_native_and_jax(warp_env):
    """Every predefined grasp of all 26 objects lifts on MuJoCo Warp as in native MuJoCo, and
    random grasps of every shape class have the same outcome as native MuJoCo and
    impl="jax" (lab.bench agree measures this on 1,000 grasps per class)."""
    jax_env = E.GraspEnv(EnvConfig(objects=agree.OBJECTS, camera=CAM))
    pre = agree.predefined_grasps(warp_env, 1, seed=3)
    rand = [agree.random_grasps(warp_env, ids, 4, seed=k)
            for k, ids in enumerate(agree.CLASSES.values())]
    states, actions = jax.tree_util.tree_map(lambda *x: jnp.concatenate(x), pre, *rand)
    n_pre = int(pre[1].shape[0])
    n = int(actions.shape[0])
    w, _ = agree.simulate(warp_env, states, actions, n)
    j, _ = agree.simulate(jax_env, states, actions, n)
    nat = agree.native(warp_env, states, actions)
    assert not w["overflow"].any()
    np.testing.assert_array_equal(w["reward"][:n_pre], 1.0)
    np.testing.assert_array_equal(nat["reward"][:n_pre], 1.0)
    np.testing.assert_allclose(w["lift"][:n_pre], nat["lift"][:n_pre], atol=0.01)
    assert 0 < nat["reward"][n_pre:].mean() < 1  # the random grasps are not all one outcome
    assert np.mean(w["reward"][n_pre:] == nat["reward"][n_pre:]) >= 0.9
    assert np.mean(w["reward"] == j["reward"]) >= 0.9


@needs_warp
def test_warp_contact_pool_follows_the_worlds_of_each_call(warp_env):
    """One world, a batch, nested batches and the training chunk's shape (vmap over a scan
    over vmapped grasps) simulate the same grasps alike; a budget too small overflows, and
    the overflowing worlds score 0 with nan and overflow set."""
    env = warp_env
    states, actions = agree.predefined_grasps(env, 1, seed=5)
    states, actions = jax.tree_util.tree_map(lambda x: x[:4], (states, actions))
    reward, info = jax.jit(jax.vmap(env.grasp))(states, actions)
    assert np.asarray(reward).tolist() == [1.0] * 4 and not np.asarray(info["overflow"]).any()
    one = jax.jit(env.grasp)(jax.tree_util.tree_map(lambda x: x[1], states), actions[1])
    assert float(one[1]["lift"]) == pytest.approx(float(info["lift"][1]), abs=1e-6)
    split = jax.tree_util.tree_map(lambda x: x.reshape((2, 2, *x.shape[1:])), (states, actions))
    _, nested = jax.jit(jax.vmap(jax.vmap(env.grasp)))(*split)
    np.testing.assert_allclose(np.asarray(nested["lift"]).ravel(), info["lift"], atol=1e-6)

    def chunk(st, act):  # per seed: 2 iterations of a batch of 2 worlds
        def it(c, x):
            r, i = jax.vmap(env.grasp)(*x)
            return c + r.sum(), i["lift"]
        st2 = jax.tree_util.tree_map(lambda x: x.reshape((1, 2, *x.shape[1:])), st)
        xs = (jax.tree_util.tree_map(lambda x: jnp.concatenate([x, x]), st2),
              jnp.concatenate([act.reshape(1, 2, 3)] * 2))
        return jax.lax.scan(it, jnp.float32(0), xs)

    total, lifts = jax.jit(jax.vmap(chunk))(*split)
    assert np.asarray(total).tolist() == [4.0, 4.0]
    np.testing.assert_allclose(np.asarray(lifts)[:, 0].ravel(), info["lift"], atol=1e-6)

    small = E.GraspEnv(EnvConfig(objects=agree.OBJECTS, impl="warp", camera=CAM,
                                 warp_contacts=2))
    reward, info = jax.jit(jax.vmap(small.grasp))(states, actions)
    assert np.asarray(info["overflow"]).all() and np.asarray(info["nan"]).all()
    assert not np.asarray(reward).any()


@needs_warp
def test_warp_frames_follow_the_combined_models_geoms(warp_env):
    """grasp_frames on MuJoCo Warp (whose model holds both meshes of the set, so its gripper
    geoms sit one later than in each object's own model) starts from the same boxes as under
    impl="jax" and scores as grasp does."""
    jax_env = E.GraspEnv(EnvConfig(objects=agree.OBJECTS, camera=CAM))
    assert warp_env.physics.mj_model.ngeom == warp_env.scene.model(25).ngeom + 1
    st = warp_env.reset(jax.random.PRNGKey(0), 25, jnp.array([0.03, -0.02, 0.4]))
    action = E.pose_to_action(E.grasp_to_world(
        jnp.asarray(warp_env.objects.block(25).grasps[0]), st.pose))
    fw = jax.jit(lambda s, a: warp_env.grasp_frames(s, a, every=56))(st, action)
    fj = jax.jit(lambda s, a: jax_env.grasp_frames(s, a, every=56))(st, action)
    np.testing.assert_allclose(fw["box_pos"][0], fj["box_pos"][0], atol=1e-5)
    np.testing.assert_allclose(fw["box_half"], fj["box_half"], atol=1e-7)
    assert float(fw["reward"]) == float(warp_env.grasp(st, action)[0]) == 1.0
    np.testing.assert_allclose(fw["box_pos"][-1], fj["box_pos"][-1], atol=0.01)
