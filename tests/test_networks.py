"""Network shapes and parameter counts (paper architecture)."""

import jax
import jax.numpy as jnp
import pytest

from wce_mjx.config import ConfigError, NetworkConfig
from wce_mjx.networks import make_networks, param_count


def _conv_params(cin: int) -> int:
    # 4 convs of 32 channels, kernels 7, 5, 5, 3, with biases
    return (7 * 7 * cin * 32 + 32) + 2 * (5 * 5 * 32 * 32 + 32) + (3 * 3 * 32 * 32 + 32)


def test_paper_shapes_and_counts():
    nets = make_networks(NetworkConfig(), (128, 128, 4), 3)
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
    nets = make_networks(NetworkConfig(channels=(4, 4), kernels=(3, 3), hidden=(8,)),
                         (16, 16, 4), 3)
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    actor, critic = jax.vmap(nets.init)(keys)
    obs = jnp.zeros((3, 2, 16, 16, 4), jnp.uint8)
    out = jax.vmap(nets.actor)(actor, obs)
    assert out.shape == (3, 2, 3)
    single = nets.actor(jax.tree_util.tree_map(lambda x: x[1], actor), obs[1])
    assert jnp.allclose(out[1], single, atol=1e-6)


def test_bfloat16_compute_keeps_float32_params():
    nets = make_networks(NetworkConfig(compute_dtype="bfloat16"), (32, 32, 4), 3)
    actor, _ = nets.init(jax.random.PRNGKey(0))
    assert all(x.dtype == jnp.float32 for x in jax.tree_util.tree_leaves(actor))
    assert nets.actor(actor, jnp.zeros((1, 32, 32, 4), jnp.uint8)).dtype == jnp.float32


def test_bad_network_settings():
    with pytest.raises(ConfigError, match="compute_dtype"):
        make_networks(NetworkConfig(compute_dtype="fp8"), (32, 32, 4), 3)
    with pytest.raises(ConfigError, match="net.channels"):
        make_networks(NetworkConfig(channels=(32,), kernels=(7, 5)), (32, 32, 4), 3)
    with pytest.raises(ValueError, match="obs_shape"):
        make_networks(NetworkConfig(), (32, 32), 3)


@pytest.mark.parametrize("size,k,s,c", [(32, 7, 2, 4), (16, 5, 2, 32), (8, 3, 2, 32), (15, 5, 2, 3),
                                        (9, 3, 1, 2), (10, 4, 2, 3), (7, 1, 3, 2)])
def test_conv_same_gradients_equal_autodiff(size, k, s, c):
    """The hand-written VJP of conv_same (canonical convolutions) equals autodiff of
    lax.conv_general_dilated, for odd and even sizes, strides 1-3 and even kernels."""
    import numpy as np

    from wce_mjx.networks import conv_same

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
    cfg = NetworkConfig(channels=(4, 4), kernels=(5, 3), hidden=(8,))
    a = make_networks(cfg, (16, 16, 4), 3)
    b = make_networks(NetworkConfig(channels=(4, 4), kernels=(5, 3), hidden=(8,),
                                    conv_grad="xla"), (16, 16, 4), 3)
    pa, _ = a.init(jax.random.PRNGKey(1))
    pb, _ = b.init(jax.random.PRNGKey(1))
    assert jax.tree_util.tree_structure(pa) == jax.tree_util.tree_structure(pb)
    ga = jax.grad(lambda p: jnp.sum(a.actor(p, obs) ** 2))(pa)
    gb = jax.grad(lambda p: jnp.sum(b.actor(p, obs) ** 2))(pa)
    for x, y in zip(jax.tree_util.tree_leaves(ga), jax.tree_util.tree_leaves(gb), strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-5, atol=1e-6)
    with pytest.raises(ConfigError, match="conv_grad"):
        NetworkConfig(conv_grad="fast").validate()
