"""The grasp world on MJX (CPU): predefined grasps, I3 cases, MJX vs native, bad inputs.

Compile budget: `jax.jit(jax.vmap(env.grasp))` is compiled ONCE at batch BATCH (module fixture)
and every physics case of this file is one world of that batch; `grasp_frames` is compiled
once more for one world. ~65 s on 2 CPU cores (measured).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wce_mjx import blocks, scene
from wce_mjx import env as E
from wce_mjx.config import CameraConfig, ConfigError, EnvConfig
from wce_mjx.lab import native

# the module's fixtures compile large programs: one pytest-xdist worker builds them once
pytestmark = pytest.mark.xdist_group("test_env")

BATCH = 64
I3 = 3
N_RANDOM_I3 = 4


def _pose(rng, half=0.12, x_range=None):
    lo, hi = x_range if x_range else (-half, half)
    return np.array([rng.uniform(lo, hi), rng.uniform(-half, half), rng.uniform(-math.pi, math.pi)],
                    np.float32)


def _pose_for_grasp(rng, grasp):
    """A random block pose whose grasp (block frame) lands inside the action's workspace."""
    while True:
        p = _pose(rng, half=0.15)
        g = np.asarray(E.grasp_to_world(jnp.asarray(grasp), jnp.asarray(p)))
        if np.abs(g[:2]).max() <= 0.145:
            return p


def _action(grasp_block_frame, block_pose):
    g = E.grasp_to_world(jnp.asarray(grasp_block_frame, jnp.float32), jnp.asarray(block_pose))
    return np.asarray(E.pose_to_action(g))


def _build_cases():
    """Every world of the batch: (tag, block_id, pose f32[3], action f32[3])."""
    rng = np.random.default_rng(1234)
    cases = []
    gid, gs = blocks.paper().all_grasps()
    for k in range(len(gid)):  # every predefined grasp, block at a random pose
        p = _pose_for_grasp(rng, gs[k])
        cases.append((f"predef{k}", int(gid[k]), p, _action(gs[k], p)))
    zero = np.zeros(3, np.float32)
    cases.append(("i3_narrow_0", I3, zero, np.zeros(3, np.float32)))
    cases.append(("i3_long_0", I3, zero, np.array([0, 0, 1.0], np.float32)))
    cases.append(("i3_empty_0", I3, zero, np.array([0.9, 0.9, 0.3], np.float32)))
    for j in range(N_RANDOM_I3):  # the same three cases with the block at random poses
        p = _pose(rng, x_range=(-0.12, -0.03))
        cases.append((f"i3_narrow_r{j}", I3, p, _action((0, 0, 0), p)))
        cases.append((f"i3_long_r{j}", I3, p, _action((0, 0, math.pi / 2), p)))
        empty = np.array([0.13, rng.uniform(-0.13, 0.13), rng.uniform(-1.5, 1.5)], np.float32)
        cases.append((f"i3_empty_r{j}", I3, p, np.asarray(E.pose_to_action(jnp.asarray(empty)))))
    cases.append(("nan_action", I3, zero, np.array([np.nan, 0, 0], np.float32)))
    cases.append(("nan_pose", I3, np.array([np.nan, 0, 0], np.float32), np.zeros(3, np.float32)))
    # traced block ids outside 1..18 are clipped: compare with the clipped id's world
    c0 = next(c for c in cases if c[1] == 1)
    c18 = next(c for c in cases if c[1] == 18)
    cases.append(("clip_low", 0, c0[2], c0[3]))
    cases.append(("clip_high", 99, c18[2], c18[3]))
    k = 0
    while len(cases) < BATCH:  # pad with predefined grasps at fresh poses
        p = _pose_for_grasp(rng, gs[k])
        cases.append((f"pad{k}", int(gid[k]), p, _action(gs[k], p)))
        k += 1
    assert len(cases) == BATCH, len(cases)
    return cases


@pytest.fixture(scope="module")
def env():
    return E.GraspEnv(EnvConfig())


@pytest.fixture(scope="module")
def batch(env):
    """Runs the batch once (one compile); returns cases, outputs and the traced function."""
    traces = [0]

    def fn(states, actions):
        traces[0] += 1
        return jax.vmap(env.grasp)(states, actions)

    f = jax.jit(fn)
    cases = _build_cases()
    states = E.State(block_id=jnp.array([c[1] for c in cases], jnp.int32),
                     pose=jnp.asarray(np.stack([c[2] for c in cases])))
    actions = jnp.asarray(np.stack([c[3] for c in cases]))
    reward, info = jax.block_until_ready(f(states, actions))
    out = {c[0]: (float(reward[i]), {k: np.asarray(v[i]) for k, v in info.items()})
           for i, c in enumerate(cases)}
    return dict(cases=cases, out=out, f=f, traces=traces, states=states, actions=actions,
                reward=np.asarray(reward), info={k: np.asarray(v) for k, v in info.items()})


def test_every_predefined_grasp_lifts_its_block(batch):
    gid, gs = blocks.paper().all_grasps()
    failed = []
    for k in range(len(gid)):
        r, info = batch["out"][f"predef{k}"]
        if r != 1.0:
            failed.append((int(gid[k]), gs[k].tolist(), float(info["lift"])))
        assert not info["nan"]
    assert not failed, f"predefined grasps that did not lift: {failed}"
    assert set(gid.tolist()) == set(range(1, 19))


def test_i3_narrow_succeeds_long_and_empty_fail(batch):
    out = batch["out"]
    for suffix in ["0"] + [f"r{j}" for j in range(N_RANDOM_I3)]:
        r, info = out[f"i3_narrow_{suffix}"]
        assert r == 1.0 and info["lift"] >= 0.075 and info["tilt"] < 10, (suffix, info)
        for bad in ("long", "empty"):
            r, info = out[f"i3_{bad}_{suffix}"]
            assert r == 0.0, (bad, suffix, info)
            assert abs(float(info["lift"])) < 0.02, (bad, suffix, info)
            assert not info["nan"]


def test_long_side_grasp_lands_fingers_on_block(batch):
    # The 8.5 cm opening cannot straddle 15 cm: the fingers land on the 5 cm top of the block
    # (simulated contact, not passing through it); in free space they reach grasp height.
    for suffix in ["0"] + [f"r{j}" for j in range(N_RANDOM_I3)]:
        _, info = batch["out"][f"i3_long_{suffix}"]
        assert abs(float(info["tip_z"]) - blocks.CUBE) < 0.005, info
        _, info = batch["out"][f"i3_empty_{suffix}"]
        assert abs(float(info["tip_z"]) - E.GRASP_TIP_Z) < 0.002, info
        assert abs(float(info["finger_gap"])) < 1e-3, info  # closed on nothing
        _, info = batch["out"][f"i3_narrow_{suffix}"]
        assert abs(float(info["tip_z"]) - E.GRASP_TIP_Z) < 0.002, info
        assert abs(float(info["finger_gap"]) - blocks.CUBE) < 0.003, info  # holds 5 cm


def test_nan_action_and_blown_up_world_score_zero(batch):
    for tag in ("nan_action", "nan_pose"):
        r, info = batch["out"][tag]
        assert r == 0.0 and bool(info["nan"]), (tag, info)
    assert int(batch["info"]["nan"].sum()) == 2


def test_nan_world_does_not_affect_the_others_and_one_compile(batch):
    cases = batch["cases"]
    i_nan = next(i for i, c in enumerate(cases) if c[0] == "nan_pose")
    states = batch["states"]
    # second call: the blown-up world replaced, and a different mix of blocks in its slot
    states2 = E.State(block_id=states.block_id.at[i_nan].set(16),
                      pose=states.pose.at[i_nan].set(0.0))
    reward2, info2 = jax.block_until_ready(batch["f"](states2, batch["actions"]))
    assert batch["traces"][0] == 1, "the batch recompiled for a new block mix"
    keep = np.arange(BATCH) != i_nan
    np.testing.assert_array_equal(np.asarray(reward2)[keep], batch["reward"][keep])
    np.testing.assert_allclose(np.asarray(info2["lift"])[keep], batch["info"]["lift"][keep],
                               atol=1e-6)
    # the replacement world is I6 at the origin gripped at its centre across its 5 cm side
    assert float(reward2[i_nan]) == 1.0 and not bool(info2["nan"][i_nan])


def test_traced_block_id_is_clipped(batch):
    out = batch["out"]
    c0 = next(c for c in batch["cases"] if c[1] == 1)
    c18 = next(c for c in batch["cases"] if c[1] == 18)
    for tag, ref in (("clip_low", c0[0]), ("clip_high", c18[0])):
        assert out[tag][0] == out[ref][0]
        np.testing.assert_allclose(out[tag][1]["lift"], out[ref][1]["lift"], atol=1e-6)


def test_mjx_matches_native_mujoco(env, batch):
    mismatches = []
    for tag, bid, pose, action in batch["cases"]:
        if tag.startswith("nan") or tag.startswith("clip"):
            continue
        r_mjx, i_mjx = batch["out"][tag]
        r_nat, i_nat = native.grasp(env, E.State(block_id=jnp.int32(bid),
                                                 pose=jnp.asarray(pose)), action)
        dz = abs(float(i_mjx["block_pos"][2]) - float(i_nat["block_pos"][2]))
        if r_mjx != r_nat or dz > 1e-2:
            mismatches.append((tag, bid, r_mjx, r_nat, dz))
    assert not mismatches, mismatches


def test_grasp_frames(env, batch):
    i = next(k for k, c in enumerate(batch["cases"]) if c[0] == "i3_narrow_r0")
    _, bid, pose, action = batch["cases"][i]
    st = E.State(block_id=jnp.int32(bid), pose=jnp.asarray(pose))
    every = 25
    fr = jax.jit(env.grasp_frames, static_argnames="every")(st, jnp.asarray(action), every=every)
    n_frames = 1 + env.n_steps // every
    assert fr["box_pos"].shape == (n_frames, 9, 3)
    assert fr["box_mat"].shape == (n_frames, 9, 3, 3)
    assert fr["box_half"].shape == (9, 3) and fr["t"].shape == (n_frames,)
    pos, mat, half, valid = env.boxes(st)
    np.testing.assert_allclose(fr["box_pos"][0, :6][valid], pos[valid], atol=1e-5)
    np.testing.assert_allclose(fr["box_mat"][0, :6][valid], mat[valid], atol=1e-5)
    # the gripper starts open above the tallest block
    fingers = fr["box_pos"][0, 7:9]
    assert float(fingers[:, 2].min() - fr["box_half"][7, 2]) >= 0.1
    # the block ends lifted; same outcome as the batched grasp
    assert float(fr["box_pos"][-1, 0, 2] - fr["box_pos"][0, 0, 2]) > 0.075
    assert float(fr["reward"]) == batch["reward"][i]
    np.testing.assert_allclose(fr["info"]["lift"], batch["info"]["lift"][i], atol=1e-5)
    assert not bool(fr["is_gripper"][:6].any()) and bool(fr["is_gripper"][6:].all())


# ----------------------------------------------------------------------------- no physics
def test_action_pose_round_trip():
    rng = np.random.default_rng(0)
    a = rng.uniform(-1, 1, (100, 3)).astype(np.float32)
    p = E.action_to_pose(jnp.asarray(a))
    assert float(jnp.abs(p[:, :2]).max()) <= 0.15 + 1e-6
    assert float(jnp.abs(p[:, 2]).max()) <= math.pi / 2 + 1e-6
    np.testing.assert_allclose(E.pose_to_action(p), a, atol=1e-5)
    # yaw is wrapped into [-pi/2, pi/2): a2 = +1 and -1 are the same grasp
    a2 = E.pose_to_action(jnp.array([0.0, 0.0, math.pi / 2]))
    np.testing.assert_allclose(a2, [0, 0, -1], atol=1e-6)
    a3 = E.pose_to_action(jnp.array([0.03, -0.06, math.pi / 2 + 0.3]))
    np.testing.assert_allclose(a3, [0.2, -0.4, -1 + 0.3 / (math.pi / 2)], atol=1e-5)


def test_grasp_to_world_moves_with_block():
    g = E.grasp_to_world(jnp.array([0.05, 0.0, 0.0]), jnp.array([0.1, 0.0, math.pi / 2]))
    np.testing.assert_allclose(g, [0.1, 0.05, -math.pi / 2], atol=1e-6)


def test_reset_distribution(env):
    keys = jax.random.split(jax.random.PRNGKey(0), 4000)
    st = jax.vmap(lambda k: env.reset(k, 5))(keys)
    p = np.asarray(st.pose)
    assert (np.asarray(st.block_id) == 5).all()
    assert np.abs(p[:, :2]).max() <= 0.15 and p[:, 2].min() >= -math.pi and p[:, 2].max() < math.pi
    assert np.abs(p[:, :2].mean(0)).max() < 0.006  # ~4 standard errors
    assert abs(p[:, 2].mean()) < 0.12
    np.testing.assert_allclose(p[:, :2].std(0), 0.15 / math.sqrt(3), rtol=0.05)
    np.testing.assert_allclose(p[:, 2].std(), math.pi / math.sqrt(3), rtol=0.05)
    st = env.reset(jax.random.PRNGKey(1), 7, jnp.array([0.01, 0.02, 0.3]))
    np.testing.assert_allclose(st.pose, [0.01, 0.02, 0.3])
    ids = jax.vmap(env.reset)(keys[:3], jnp.array([0, 5, 40])).block_id
    np.testing.assert_array_equal(ids, [1, 5, 18])  # traced ids are clipped


def test_boxes_rest_on_table(env):
    for b in blocks.paper().blocks:
        st = env.reset(jax.random.PRNGKey(b.id), b.id)
        pos, mat, half, valid = env.boxes(st)
        pos, half, valid = np.asarray(pos), np.asarray(half), np.asarray(valid)
        assert valid.sum() == b.n_cubes
        np.testing.assert_allclose((pos - half)[valid, 2].min(), 0.0, atol=1e-6)
        np.testing.assert_allclose((pos + half)[valid, 2].max(), b.height, atol=1e-6)
        np.testing.assert_allclose(pos[valid, :2].mean(0), st.pose[:2], atol=1e-6)


def test_observe_depth_of_block_top():
    env = E.GraspEnv(EnvConfig(camera=CameraConfig(image_size=32)))
    states = E.State(block_id=jnp.array([3, 9, 3]),
                     pose=jnp.array([[0, 0, 0], [0, 0, 0.5], [0.1, 0.1, 0]], jnp.float32))
    obs = np.asarray(jax.jit(jax.vmap(env.observe))(states))
    assert obs.shape == (3, 32, 32, 4) and obs.dtype == np.uint8
    c = 16  # pixel (15..16) straddles the image centre; the block covers both
    assert abs(int(obs[0, c, c, 3]) - round(255 * 0.05 / 0.15)) <= 1  # I3: 5 cm tall
    assert abs(int(obs[1, c, c, 3]) - round(255 * 0.10 / 0.15)) <= 1  # tower2: 10 cm
    assert int(obs[2, c, c, 3]) == 0  # the I3 moved away: table
    assert int(obs[0, 0, 0, 3]) == 0  # corner: table


def test_envs_of_one_config_share_the_batched_programs():
    """A second env of an equal config is equal (and hashes alike), so `batch_reset` and
    `batch_observe` reuse the first one's trace and executable; another config is another
    env."""
    cfg = EnvConfig(camera=CameraConfig(image_size=16))
    a, b = E.GraspEnv(cfg), E.GraspEnv(cfg)
    assert a == b and hash(a) == hash(b) and a is not b
    assert a != E.GraspEnv(EnvConfig(camera=CameraConfig(image_size=8)))
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    ids = jnp.array([3, 9], jnp.int32)
    obs_a = E.batch_observe(a, E.batch_reset(a, keys, ids))
    sizes = (E.batch_reset._cache_size(), E.batch_observe._cache_size())
    obs_b = E.batch_observe(b, E.batch_reset(b, keys, ids))
    assert (E.batch_reset._cache_size(), E.batch_observe._cache_size()) == sizes
    np.testing.assert_array_equal(np.asarray(obs_a), np.asarray(obs_b))
    assert obs_a.shape == (2, 16, 16, 4)


def test_bad_inputs(env):
    key = jax.random.PRNGKey(0)
    for bad in (0, 19, -3):
        with pytest.raises(ValueError, match="block_id"):
            env.reset(key, bad)
    with pytest.raises(ValueError, match="block_id"):
        env.reset(key, 3.0)
    with pytest.raises(ValueError, match="pose"):
        env.reset(key, 3, jnp.zeros(2))
    st = env.reset(key, 3)
    with pytest.raises(ValueError, match="action"):
        env.grasp(st, jnp.zeros(2))
    states = jax.vmap(lambda k: env.reset(k, 3))(jax.random.split(key, 4))
    with pytest.raises(ValueError, match="action"):
        jax.vmap(env.grasp)(states, jnp.zeros((4, 4)))
    with pytest.raises(ValueError, match="every"):
        env.grasp_frames(st, jnp.zeros(3), every=0)
    with pytest.raises(ValueError, match="action"):
        E.action_to_pose(jnp.zeros((5, 2)))
    with pytest.raises(ConfigError, match="env.dt"):
        EnvConfig(dt=0.0).validate()
    with pytest.raises(ConfigError, match="env.success_rise"):
        EnvConfig(success_rise=0.5).validate()
    with pytest.raises(ConfigError, match="env.max_contact_points"):
        EnvConfig(max_contact_points=0).validate()
    with pytest.raises(ConfigError, match="env.camera.image_size"):
        EnvConfig(camera=CameraConfig(image_size=2)).validate()
    with pytest.raises(ValueError, match="block_id"):
        env.scene.model(19)


def test_native_model_layout(env):
    m = env.scene.model(18)
    layout = env.scene.layout
    assert (m.nq, m.nv, m.nu) == (scene.NQ, scene.NV, scene.NU)
    assert m.nmat >= 1
    assert all(m.geom_group[g] == scene.GRIPPER_GROUP for g in layout.gripper)
    assert all(m.geom_group[g] != scene.GRIPPER_GROUP for g in layout.cubes)
    b = blocks.paper().block(18)
    np.testing.assert_allclose(m.body_mass[1], b.mass)
    np.testing.assert_allclose(m.geom_pos[list(layout.cubes)], b.cube_centres, atol=1e-9)
    # collision pairs: cubes-table and fingers-cubes only (as MJX enumerates them)
    from mujoco.mjx._src import collision_driver

    pairs = {frozenset((g1, g2)) for g1, g2, _ in collision_driver.geom_pairs(m)}
    ok = {frozenset((layout.table, c)) for c in layout.cubes}
    ok |= {frozenset((f, c)) for f in layout.fingers for c in layout.cubes}
    assert pairs == ok
