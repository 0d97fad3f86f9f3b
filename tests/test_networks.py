"""Network shapes and parameter counts; the critics' grasp-aligned views."""

import json
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wce_mjx import layers, networks
from wce_mjx.config import CameraConfig, ConfigError, EnvConfig, NetworkConfig
from wce_mjx.networks import make_networks, param_count

PAPER = NetworkConfig(critic="paper")


def _conv_params(cin: int) -> int:
    # 4 convs of 32 channels, kernels 7, 5, 5, 3, with biases
    return (7 * 7 * cin * 32 + 32) + 2 * (5 * 5 * 32 * 32 + 32) + (3 * 3 * 32 * 32 + 32)


def test_paper_shapes_and_counts():
    nets = make_networks(PAPER, (128, 128, 4), 3)
    actor, critic = nets.init(jax.random.PRNGKey(0))
    flat = 8 * 8 * 32  # 128 / 2^4 = 8 (SAME padding, stride 2)
    fc = lambda fin, fout: fin * 300 + 300 + 300 * 200 + 200 + 200 * fout + fout  # noqa: E731
    assert param_count(actor) == _conv_params(4) + fc(flat, 3)
    assert param_count(critic) == _conv_params(4) + fc(flat + 3, 1)
    obs = jax.random.randint(jax.random.PRNGKey(1), (5, 128, 128, 4), 0, 256).astype(jnp.uint8)
    a = nets.actor(actor, obs)
    assert a.shape == (5, 3) and bool(jnp.all(jnp.abs(a) <= 1))
    h = nets.features(critic, obs)
    assert h.shape == (5, flat)
    q = nets.critic(critic, obs, a)
    assert q.shape == (5,) and bool(jnp.all((q >= 0) & (q <= 1)))
    assert jnp.allclose(q, nets.q_from_features(critic, h, a))


def test_params_vmap_over_seeds():
    nets = make_networks(NetworkConfig(channels=(4, 4), kernels=(3, 3), hidden=(8,),
                                       critic="paper"), (16, 16, 4), 3)
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    actor, critic = jax.vmap(nets.init)(keys)
    obs = jnp.zeros((3, 2, 16, 16, 4), jnp.uint8)
    out = jax.vmap(nets.actor)(actor, obs)
    assert out.shape == (3, 2, 3)
    single = nets.actor(jax.tree_util.tree_map(lambda x: x[1], actor), obs[1])
    assert jnp.allclose(out[1], single, atol=1e-6)


def test_an_eager_call_is_one_program():
    """init, actor, critic and critic_members are each one jitted program per networks and
    shapes (an eager call compiles one program, not every op), and stay pure functions of
    their inputs: jitted again from outside, they give the same values."""
    nets = make_networks(NetworkConfig(channels=(4, 4), kernels=(3, 3), hidden=(8,),
                                       critic="paper"), (16, 16, 4), 3)
    before = networks.Networks.critic._cache_size()
    actor, critic = nets.init(jax.random.PRNGKey(0))
    obs, a = jnp.zeros((2, 16, 16, 4), jnp.uint8), jnp.zeros((2, 3))
    q = nets.critic(critic, obs, a)
    nets.critic(critic, obs, a)
    assert networks.Networks.critic._cache_size() == before + 1
    np.testing.assert_allclose(q, jax.jit(lambda c: nets.critic(c, obs, a))(critic), atol=1e-6)
    np.testing.assert_allclose(nets.actor(actor, obs), jax.jit(nets.actor)(actor, obs),
                               atol=1e-6)


def test_bfloat16_compute_keeps_float32_params():
    nets = make_networks(NetworkConfig(compute_dtype="bfloat16", critic="paper"), (32, 32, 4), 3)
    actor, _ = nets.init(jax.random.PRNGKey(0))
    assert all(x.dtype == jnp.float32 for x in jax.tree_util.tree_leaves(actor))
    assert nets.actor(actor, jnp.zeros((1, 32, 32, 4), jnp.uint8)).dtype == jnp.float32


def test_bad_network_settings():
    with pytest.raises(ConfigError, match="compute_dtype"):
        NetworkConfig(compute_dtype="fp8").validate()
    with pytest.raises(ConfigError, match="net.channels"):
        NetworkConfig(channels=(32,), kernels=(7, 5)).validate()
    with pytest.raises(ValueError, match="obs_shape"):
        make_networks(PAPER, (32, 32), 3)
    with pytest.raises(ConfigError, match="net.critic"):
        NetworkConfig(critic="crop").validate()
    with pytest.raises(ConfigError, match="net.fmap_strides"):
        NetworkConfig(critic="fmap", fmap_strides=(1, 2)).validate()
    with pytest.raises(ValueError, match="need the env config"):
        make_networks(NetworkConfig(critic="glimpse"), (32, 32, 4), 3)
    with pytest.raises(ValueError, match="not \\[S, S, C\\]"):
        make_networks(NetworkConfig(critic="glimpse"), (3,), 1, env=EnvConfig())
    with pytest.raises(ValueError, match="image_size"):
        make_networks(NetworkConfig(actor="coord"), (32, 32, 4), 3, env=EnvConfig())


@pytest.mark.parametrize("size,k,s,c", [(32, 7, 2, 4), (16, 5, 2, 32), (8, 3, 2, 32), (15, 5, 2, 3),
                                        (9, 3, 1, 2), (10, 4, 2, 3), (7, 1, 3, 2)])
def test_conv_same_gradients_equal_autodiff(size, k, s, c):
    """The hand-written VJP of conv_same (canonical convolutions) equals autodiff of
    lax.conv_general_dilated, for odd and even sizes, strides 1-3 and even kernels."""
    import numpy as np

    from wce_mjx.layers import conv_same

    def ref(x, w):
        return jax.lax.conv_general_dilated(x, w, (s, s), "SAME",
                                            dimension_numbers=("NHWC", "HWIO", "NHWC"))

    kx, kw, kd = jax.random.split(jax.random.PRNGKey(size * k + s), 3)
    x = jax.random.normal(kx, (3, size, size + 1, c))
    w = jax.random.normal(kw, (k, k, c, 5))
    y, vjp_ref = jax.vjp(ref, x, w)
    y2, vjp = jax.vjp(lambda x, w: conv_same(x, w, s), x, w)
    np.testing.assert_allclose(np.asarray(y2), np.asarray(y), rtol=1e-5, atol=1e-5)
    dy = jax.random.normal(kd, y.shape)
    for got, want in zip(vjp(dy), vjp_ref(dy), strict=True):
        np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-4, atol=1e-4)


def test_conv_grad_settings_give_the_same_networks():
    """conv_grad 'explicit' and 'xla': same parameters, outputs and gradients."""
    import numpy as np

    obs = jax.random.randint(jax.random.PRNGKey(0), (4, 16, 16, 4), 0, 256).astype(jnp.uint8)
    cfg = NetworkConfig(channels=(4, 4), kernels=(5, 3), hidden=(8,), critic="paper")
    a = make_networks(cfg, (16, 16, 4), 3)
    b = make_networks(NetworkConfig(channels=(4, 4), kernels=(5, 3), hidden=(8,),
                                    conv_grad="xla", critic="paper"), (16, 16, 4), 3)
    pa, _ = a.init(jax.random.PRNGKey(1))
    pb, _ = b.init(jax.random.PRNGKey(1))
    assert jax.tree_util.tree_structure(pa) == jax.tree_util.tree_structure(pb)
    ga = jax.grad(lambda p: jnp.sum(a.actor(p, obs) ** 2))(pa)
    gb = jax.grad(lambda p: jnp.sum(b.actor(p, obs) ** 2))(pa)
    for x, y in zip(jax.tree_util.tree_leaves(ga), jax.tree_util.tree_leaves(gb), strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-5, atol=1e-6)
    with pytest.raises(ConfigError, match="conv_grad"):
        NetworkConfig(conv_grad="fast").validate()


ENV64 = EnvConfig(camera=CameraConfig(image_size=64))


def test_glimpse_critic_shapes_and_counts():
    """The glimpse critic is the paper's conv stack + FC on a 40 x 40 crop (flatten 3x3x32),
    with no trunk; one state's image serves many actions (the search's use)."""
    env = EnvConfig()
    nets = make_networks(NetworkConfig(), (128, 128, 4), 3, env=env)
    _, critic = nets.init(jax.random.PRNGKey(0))
    assert set(critic) == {"head"}
    fc = 3 * 3 * 32 * 300 + 300 + 300 * 200 + 200 + 200 + 1
    assert param_count(critic) == _conv_params(4) + fc
    obs = jax.random.randint(jax.random.PRNGKey(1), (5, 128, 128, 4), 0, 256).astype(jnp.uint8)
    a = jax.random.uniform(jax.random.PRNGKey(2), (5, 3), minval=-1, maxval=1)
    q = nets.critic(critic, obs, a)
    assert q.shape == (5,) and bool(jnp.all((q >= 0) & (q <= 1)))
    z = nets.head_pre(critic, nets.features(critic, obs))
    per_state = jnp.stack([nets.q_from_pre(critic, z[i], a[i:i + 1])[0] for i in range(5)])
    np.testing.assert_allclose(np.asarray(per_state), np.asarray(q), rtol=1e-5, atol=1e-6)


def _crop(env, block_pose, grasp_pose, px=20):
    from wce_mjx.env import GraspEnv, pose_to_action

    world = GraspEnv(env)
    obs = world.observe(world.reset(jax.random.PRNGKey(0), 5, jnp.asarray(block_pose,
                                                                         jnp.float32)))
    a = pose_to_action(jnp.asarray(grasp_pose, jnp.float32), env)
    return np.asarray(layers.glimpse(obs, a, env, px, 0.24, 0.05))


def test_glimpse_moves_and_turns_with_the_scene():
    """Move and turn the block and the grasp together (a rigid motion of the table): the
    crop stays the same, up to resampling and perspective; turning only the grasp changes it.
    Also: a grasp across the 1x3 bar's middle sees the bar along the crop's columns (the
    fingers close along its rows)."""
    base = _crop(ENV64, [0.02, -0.03, 0.4], [0.02, -0.03, 0.4])
    th, t = 1.1, np.array([0.05, 0.04])
    rot = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    xy = rot @ np.array([0.02, -0.03]) + t
    moved = _crop(ENV64, [*xy, 0.4 + th], [*xy, 0.4 + th])
    other_yaw = _crop(ENV64, [*xy, 0.4 + th], [*xy, 0.4 - th])
    same, different = np.abs(base - moved).mean(), np.abs(base - other_yaw).mean()
    assert same < 0.25 * different, (same, different)
    depth = base[..., 3] > 0.1  # the bar is 5 cm tall, the table 0
    rows, cols = np.nonzero(depth)
    assert np.ptp(cols) > 2 * np.ptp(rows), (np.ptp(rows), np.ptp(cols))


def test_glimpse_critic_gradient_reaches_the_action():
    """dQ/da flows through the crop's sampling grid (the actor's gradient in DDPG)."""
    env = EnvConfig(camera=CameraConfig(image_size=32))
    nets = make_networks(NetworkConfig(channels=(4, 4), kernels=(3, 3), hidden=(8,),
                                       crop_px=12), (32, 32, 4), 3, env=env)
    _, critic = nets.init(jax.random.PRNGKey(0))
    obs = jax.random.randint(jax.random.PRNGKey(1), (3, 32, 32, 4), 0, 256).astype(jnp.uint8)
    g = jax.grad(lambda a: jnp.sum(nets.critic(critic, obs, a)))(jnp.full((3, 3), 0.1))
    assert np.all(np.isfinite(np.asarray(g))) and np.all(np.abs(np.asarray(g)).sum(1) > 0)


def test_bilinear_matches_pixels_and_interpolates():
    img = jnp.arange(5 * 6 * 2, dtype=jnp.float32).reshape(5, 6, 2)
    rc = jnp.array([[2.0, 3.0], [2.5, 3.0], [1.0, 4.25], [-3.0, 1.0]])
    got = np.asarray(layers.bilinear(img, rc))
    np.testing.assert_allclose(got[0], img[2, 3])
    np.testing.assert_allclose(got[1], (img[2, 3] + img[3, 3]) / 2)
    np.testing.assert_allclose(got[2], 0.75 * img[1, 4] + 0.25 * img[1, 5])
    np.testing.assert_allclose(got[3], 0.0)  # outside the image


def test_coord_actor_and_fmap_critic():
    """The CoordConv actor sees 2 more input channels (the pixel's action coordinates, +-1 at
    the workspace edges); the fmap critic's features are its conv map, shared across actions."""
    env = EnvConfig(camera=CameraConfig(image_size=32, fovy_deg=24))
    xy = layers.action_coords(env)
    half = env.workspace_half / (math.tan(math.radians(12)) * env.camera.height)
    np.testing.assert_allclose(xy[0, -1], [(31.5 / 16 - 1) / half, (1 - 0.5 / 16) / half],
                               rtol=1e-5)
    cfg = NetworkConfig(channels=(4, 4), kernels=(3, 3), hidden=(8,), actor="coord",
                        critic="fmap", fmap_strides=(1, 2), patch_px=5)
    nets = make_networks(cfg, (32, 32, 4), 3, env=env)
    actor, critic = nets.init(jax.random.PRNGKey(0))
    assert actor["trunk"]["params"]["Conv_0"]["kernel"].shape == (3, 3, 6, 4)
    obs = jax.random.randint(jax.random.PRNGKey(1), (2, 32, 32, 4), 0, 256).astype(jnp.uint8)
    h = nets.features(critic, obs)
    assert h.shape == (2, 16, 16, 4)
    a = jnp.zeros((7, 3))
    assert nets.q_from_pre(critic, nets.head_pre(critic, h)[0], a).shape == (7,)


def test_spatial_actor_reads_out_where_its_features_are():
    """The spatial-softmax actor's features are expected positions in action coordinates: the
    map cells' coordinates are the pixel coordinates averaged over each cell, every keypoint
    lies inside the map's coordinate range, and a channel that fires at one spot alone (a
    sharp softmax) reads out that spot's coordinates."""
    env = EnvConfig(camera=CameraConfig(image_size=32, fovy_deg=24))
    xy = layers.action_coords(env)
    cells = layers.map_coords(env, 2)
    assert cells.shape == (16, 16, 2)
    np.testing.assert_allclose(cells[3, 5], xy[6:8, 10:12].mean(axis=(0, 1)), rtol=1e-6)
    cfg = NetworkConfig(channels=(4, 4), kernels=(3, 3), hidden=(8,), actor="spatial",
                        fmap_strides=(1, 2))
    nets = make_networks(cfg, (32, 32, 4), 3, env=env)
    actor, _ = nets.init(jax.random.PRNGKey(0))
    obs = jax.random.randint(jax.random.PRNGKey(1), (5, 32, 32, 4), 0, 256).astype(jnp.uint8)
    kp = nets.trunk.apply(actor["trunk"], obs)
    assert kp.shape == (5, 8)  # (a0, a1) of each of the 4 channels
    lo, hi = cells.reshape(-1, 2).min(0), cells.reshape(-1, 2).max(0)
    pts = np.asarray(kp).reshape(5, 4, 2)
    assert np.all(pts >= lo - 1e-6) and np.all(pts <= hi + 1e-6)
    # one bright pixel block in an otherwise black image, a cold softmax: the channel that
    # sees it (the last conv's response there dominates) points at it
    img = np.zeros((1, 32, 32, 4), np.uint8)
    img[0, 20:22, 8:10] = 255
    sharp = jax.tree_util.tree_map(lambda x: x, actor["trunk"])
    sharp["params"]["log_temperature"] = jnp.full((4,), -8.0)
    got = np.asarray(nets.trunk.apply(sharp, jnp.asarray(img))).reshape(4, 2)
    target = cells[10, 4]
    assert np.min(np.linalg.norm(got - target, axis=1)) < 0.25
    g = jax.grad(lambda p: jnp.sum(nets.actor(p, obs)))(actor)
    assert float(jnp.abs(g["trunk"]["params"]["log_temperature"]).sum()) > 0
    assert nets.actor(actor, obs).shape == (5, 3)
    with pytest.raises(ValueError, match="need"):
        make_networks(cfg, (32, 32, 4), 3)  # no env: it cannot place its keypoints



def test_networks_come_by_name():
    """The registries hold the names configs validate against; a registered constructor gets
    the NetworkConfig fields and context it names, and make_networks builds it."""
    from wce_mjx import config

    assert tuple(networks.ACTORS) == config.ACTORS
    assert tuple(networks.CRITICS) == config.CRITICS
    with pytest.raises(TypeError, match="keyword-only"):
        networks.actor("bad")(lambda hidden: None)  # positional
    with pytest.raises(TypeError, match="widths"):
        networks.critic("bad")(lambda *, widths: None)  # not a NetworkConfig field
    assert "bad" not in networks.ACTORS and "bad" not in networks.CRITICS
    seen = {}

    def tiny(*, action_dim, hidden, dtype):
        seen.update(action_dim=action_dim, hidden=hidden, dtype=dtype)
        return networks.Parts(layers.FlatTrunk(), layers.MLPHead(hidden, action_dim))

    networks.ACTORS["tiny"] = tiny
    try:
        nets = make_networks(NetworkConfig(critic="paper", actor="tiny", hidden=(5,)), (4,), 2,
                             env=EnvConfig())
    finally:
        del networks.ACTORS["tiny"]
    assert seen == {"action_dim": 2, "hidden": (5,), "dtype": jnp.float32}
    actor, _ = nets.init(jax.random.PRNGKey(0))
    assert nets.actor(actor, jnp.zeros((3, 4))).shape == (3, 2)
    with pytest.raises(ValueError, match="net.actor: unknown 'tiny'"):
        make_networks(NetworkConfig(actor="tiny"), (32, 32, 4), 3, env=ENV32)


ENV32 = EnvConfig(camera=CameraConfig(image_size=32))
SMALL = dict(channels=(4, 4), kernels=(5, 3), hidden=(8, 6), fmap_strides=(1, 2), crop_px=12,
             patch_px=5)
# every actor and critic, each stride setting, bfloat16 / xla, vector observations, the default
INIT_CASES = {"default": None, "vector": None,
              "paper/paper": dict(stride=1, actor_strides=(2, 1), compute_dtype="bfloat16",
                                  conv_grad="xla"),
              "paper/coord": dict(actor="coord"),
              "glimpse/coord": dict(critic="glimpse", actor="coord", actor_strides=(1, 2)),
              "fmap/spatial": dict(critic="fmap", actor="spatial")}
INIT_REFERENCE = Path(__file__).parent / "data" / "init_params.json"


def init_summary(name: str) -> dict[str, list]:
    """{"actor"/"critic": [[path, shape, dtype, sum, sum of squares, projection], ...]} of
    `nets.init(PRNGKey(7))` for INIT_CASES[name]; the projection is the leaf's dot product
    with fixed normal weights, so a change of any value (or of their order) shows."""
    if name == "vector":
        nets = make_networks(NetworkConfig(critic="paper", hidden=(8, 6)), (3,), 1, "value")
    elif name == "default":
        nets = make_networks(NetworkConfig(), (32, 32, 4), 3, env=ENV32)
    else:
        cfg = NetworkConfig(**{**SMALL, "critic": "paper", **INIT_CASES[name]})
        nets = make_networks(cfg, (32, 32, 4), 3, env=ENV32)
    out = {}
    for which, tree in zip(("actor", "critic"), jax.jit(nets.init)(jax.random.PRNGKey(7)),
                           strict=True):
        rows = []
        for path, x in jax.tree_util.tree_leaves_with_path(tree):
            dtype, x = str(np.asarray(x).dtype), np.asarray(x, np.float64)
            w = np.random.default_rng(x.size).standard_normal(x.size)
            rows.append([jax.tree_util.keystr(path), list(x.shape), dtype, float(x.sum()),
                         float((x ** 2).sum()), float(x.ravel() @ w)])
        out[which] = rows
    return out


@pytest.mark.parametrize("name", list(INIT_CASES))
def test_initial_parameters_are_the_recorded_ones(name):
    """Same key, same parameters as recorded at 231fb97 (before the networks came from a
    registry; `python tests/test_networks.py` rewrites the record): leaf names, shapes and
    dtypes exactly (saved runs load by them), values to float rounding (compile flags may
    change the last bits)."""
    want = json.loads(INIT_REFERENCE.read_text())[name]
    got = init_summary(name)
    for which in ("actor", "critic"):
        assert [r[:3] for r in got[which]] == [r[:3] for r in want[which]], which
        np.testing.assert_allclose(np.array([r[3:] for r in got[which]]),
                                   np.array([r[3:] for r in want[which]]), rtol=1e-5,
                                   atol=1e-5, err_msg=which)


if __name__ == "__main__":
    INIT_REFERENCE.parent.mkdir(exist_ok=True)
    cases = {n: init_summary(n) for n in INIT_CASES}
    INIT_REFERENCE.write_text("{\n" + ",\n".join(  # one leaf a line
        f"{json.dumps(n)}: {{" + ", ".join(
            f"{json.dumps(w)}: [\n  " + ",\n  ".join(json.dumps(r) for r in rows) + "]"
            for w, rows in c.items()) + "}" for n, c in cases.items()) + "\n}\n")
    print(f"wrote {INIT_REFERENCE}")
