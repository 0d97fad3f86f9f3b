"""Actor and critic networks of the paper, as flax modules with plain-pytree parameters.

Paper (section IV-A): 4 conv layers (32 channels, stride 2, kernels 7, 5, 5, 3), flatten,
FC 300, FC 200, then 3 outputs (actor) or 1 (critic); the critic's action joins the
flattened conv output. Each network has its own trunk (the paper does not share them).

The critic is split into `features(s)` (the conv trunk, run once per state) and
`q_from_features(h, a)` (the head), so a search over actions evaluates the trunk once per
state and only the head per sampled action (`wce_mjx.search`).

Critic output kinds:
- "probability" (grasping): the head returns a logit; Q = sigmoid(logit) is the predicted
  success probability in [0, 1], trained with binary cross-entropy against the TD target
  (the reward, in one-step episodes). BCE is the proper loss for a Bernoulli outcome and its
  gradient does not vanish when the sigmoid saturates, unlike squared error on sigmoid(logit).
- "value" (generic returns, e.g. Pendulum): Q = the head's output, trained with squared error.

Parameters: `{"trunk": ..., "head": ...}` dicts of arrays, so `jax.vmap` over a leading seed
axis works on them directly.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from typing import Any

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp

from wce_mjx.config import NetworkConfig

Params = Any  # a pytree of arrays

_DN = ("NHWC", "HWIO", "NHWC")


def _same_pads(size: int, k: int, s: int) -> tuple[int, int, int]:
    """(output size, low pad, high pad) of a SAME convolution along one axis."""
    out = -(-size // s)
    p = max((out - 1) * s + k - size, 0)
    return out, p // 2, p - p // 2


@functools.partial(jax.custom_vjp, nondiff_argnums=(2,))
def conv_same(x: jax.Array, w: jax.Array, stride: int) -> jax.Array:
    """SAME convolution, x [B, H, W, I] (NHWC), w [kh, kw, I, O] (HWIO), stride s -> [B, Ho,
    Wo, O]; its gradients are written as canonical convolutions (batch-spatial-feature
    layouts, explicit transposes), which XLA compiles well inside loops too."""
    return jax.lax.conv_general_dilated(x, w, (stride, stride), "SAME", dimension_numbers=_DN)


def _conv_same_fwd(x, w, stride):
    return conv_same(x, w, stride), (x, w)


def _conv_same_bwd(s, res, dy):
    x, w = res
    kh, kw = w.shape[:2]
    (ho, lh, _), (wo, lw, _) = _same_pads(x.shape[1], kh, s), _same_pads(x.shape[2], kw, s)
    # dw[i, j, c, o] = sum_{b, y, z} xpad[b, s*y + i, s*z + j, c] dy[b, y, z, o]: a conv with
    # the input channels as its batch and the batch as its features, dy dilated by s.
    hi_h = (ho - 1) * s + kh - x.shape[1] - lh
    hi_w = (wo - 1) * s + kw - x.shape[2] - lw
    dwt = jax.lax.conv_general_dilated(
        jnp.transpose(x, (3, 1, 2, 0)).astype(dy.dtype), jnp.transpose(dy, (1, 2, 0, 3)),
        (1, 1), ((lh, hi_h), (lw, hi_w)), rhs_dilation=(s, s), dimension_numbers=_DN)
    dw = jnp.transpose(dwt, (1, 2, 0, 3)).astype(w.dtype)
    # dx: dy dilated by s, correlated with the flipped kernel (in/out swapped), padded to H, W
    wf = jnp.transpose(w[::-1, ::-1], (0, 1, 3, 2)).astype(dy.dtype)
    pad_h = (kh - 1 - lh, x.shape[1] + lh - (ho - 1) * s - 1)
    pad_w = (kw - 1 - lw, x.shape[2] + lw - (wo - 1) * s - 1)
    dx = jax.lax.conv_general_dilated(dy, wf, (1, 1), (pad_h, pad_w), lhs_dilation=(s, s),
                                      dimension_numbers=_DN).astype(x.dtype)
    return dx, dw


conv_same.defvjp(_conv_same_fwd, _conv_same_bwd)


class Conv(nn.Module):
    """nn.Conv (SAME padding, square kernel and stride, same parameters and initialisers)
    built on `conv_same`."""

    features: int
    kernel: int
    stride: int
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        w = self.param("kernel", nn.initializers.lecun_normal(),
                       (self.kernel, self.kernel, x.shape[-1], self.features), jnp.float32)
        b = self.param("bias", nn.initializers.zeros_init(), (self.features,), jnp.float32)
        lead = x.shape[:-3]
        y = conv_same(x.reshape((-1, *x.shape[-3:])).astype(self.dtype), w.astype(self.dtype),
                      self.stride)
        return y.reshape((*lead, *y.shape[1:])) + b.astype(self.dtype)


class ConvTrunk(nn.Module):
    """uint8/float [..., S, S, C] image -> float32 [..., F] flattened conv features.

    Pixels are scaled to [0, 1]. SAME padding, ReLU after every conv.
    """

    channels: Sequence[int]
    kernels: Sequence[int]
    stride: int
    dtype: Any = jnp.float32
    conv_grad: str = "explicit"  # NetworkConfig.conv_grad

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        x = obs.astype(self.dtype) / jnp.asarray(255.0, self.dtype)
        for c, k in zip(self.channels, self.kernels, strict=True):
            if self.conv_grad == "explicit":
                x = Conv(c, k, self.stride, self.dtype)(x)
            else:
                x = nn.Conv(c, (k, k), strides=(self.stride, self.stride), padding="SAME",
                            dtype=self.dtype, param_dtype=jnp.float32)(x)
            x = nn.relu(x)
        return x.reshape(x.shape[:-3] + (-1,)).astype(jnp.float32)


class FlatTrunk(nn.Module):
    """float [..., D] vector observation -> float32 [..., D] (no learned trunk)."""

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        return obs.astype(jnp.float32)


class MLPHead(nn.Module):
    """[..., F] (+ optional action [..., A]) -> [..., out]: FC hidden... with ReLU, then linear."""

    hidden: Sequence[int]
    out: int
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, h: jax.Array, a: jax.Array | None = None) -> jax.Array:
        x = h if a is None else jnp.concatenate([h, a.astype(h.dtype)], axis=-1)
        x = x.astype(self.dtype)
        for n in self.hidden:
            x = nn.relu(nn.Dense(n, dtype=self.dtype, param_dtype=jnp.float32)(x))
        return nn.Dense(self.out, dtype=self.dtype, param_dtype=jnp.float32)(x).astype(
            jnp.float32)


class CriticHead(nn.Module):
    """Q head on (h [..., F], a [..., A]) -> logit [..., 1]: FC hidden... with ReLU, then linear.

    The first layer acts on the concatenation [h; a] (paper), written as the sum of two
    products, W [h; a] + b = (W_h h + b) + W_a a, so that `pre(h)` (the F x H1 product) can
    run once per state and `post(z, a)` once per sampled action (`wce_mjx.search`).
    """

    hidden: Sequence[int]
    feature_dim: int  # F, to initialise the split first layer exactly as one Dense on [h; a]
    action_dim: int  # A
    dtype: Any = jnp.float32

    def setup(self) -> None:
        dense = lambda n, **kw: nn.Dense(n, dtype=self.dtype, param_dtype=jnp.float32, **kw)  # noqa: E731
        # flax's default (LeCun normal) on a Dense over [h; a] draws every kernel entry with
        # variance 1 / (F + A); the two parts keep that variance despite their own fan-ins.
        fan = self.feature_dim + self.action_dim
        part = lambda n: nn.initializers.variance_scaling(n / fan, "fan_in", "truncated_normal")  # noqa: E731
        self.in_h = dense(self.hidden[0], kernel_init=part(self.feature_dim))
        self.in_a = dense(self.hidden[0], use_bias=False, kernel_init=part(self.action_dim))
        self.layers = [dense(n) for n in self.hidden[1:]]
        self.out = dense(1)

    def pre(self, h: jax.Array) -> jax.Array:
        return self.in_h(h.astype(self.dtype))

    def post(self, z: jax.Array, a: jax.Array) -> jax.Array:
        x = nn.relu(z + self.in_a(a.astype(self.dtype)))
        for layer in self.layers:
            x = nn.relu(layer(x))
        return self.out(x).astype(jnp.float32)

    def __call__(self, h: jax.Array, a: jax.Array) -> jax.Array:
        return self.post(self.pre(h), a)


@dataclasses.dataclass(frozen=True)
class Networks:
    """The actor and critic as pure functions of (params, inputs).

    actor(params, obs[..., *obs_shape]) -> action float32[..., action_dim] in [-1, 1]
    features(params, obs) -> h float32[..., F]           (critic trunk)
    q_logit_from_features(params, h, a) -> float32[...]  (critic head, before the output map)
    q_from_features(params, h, a) -> float32[...]        (probability or value)
    critic(params, obs, a) -> float32[...]
    head_pre(params, h) -> z [..., H1]; q_from_pre(params, z, a) -> q: the head split at its
    first layer, q_from_pre(p, head_pre(p, h), a) == q_from_features(p, h, a).
    """

    config: NetworkConfig
    obs_shape: tuple[int, ...]
    action_dim: int
    critic_output: str  # "probability" | "value"
    trunk: nn.Module
    actor_head: nn.Module
    critic_head: nn.Module

    def init(self, key: chex.PRNGKey) -> tuple[Params, Params]:
        """Fresh (actor_params, critic_params) for one agent."""
        ka, kb, kc, kd = jax.random.split(key, 4)
        obs = jnp.zeros((1, *self.obs_shape), jnp.uint8 if len(self.obs_shape) == 3
                        else jnp.float32)
        actor_trunk = self.trunk.init(ka, obs)
        h_actor = self.trunk.apply(actor_trunk, obs)
        actor = {"trunk": actor_trunk, "head": self.actor_head.init(kb, h_actor)}
        critic_trunk = self.trunk.init(kc, obs)
        h = self.trunk.apply(critic_trunk, obs)
        a = jnp.zeros((1, self.action_dim), jnp.float32)
        critic = {"trunk": critic_trunk, "head": self.critic_head.init(kd, h, a)}
        return actor, critic

    def check_params(self, params: Params, which: str) -> None:
        """ValueError naming `which` ('actor_params'/'critic_params') unless `params` has the
        structure and shapes these networks make (checked by abstract evaluation, no compile)."""
        want = _abstract_params(self)[0 if which.startswith("actor") else 1]
        ok = jax.tree_util.tree_structure(want) == jax.tree_util.tree_structure(params) and all(
            tuple(jnp.shape(g)) == w.shape for g, w in zip(
                jax.tree_util.tree_leaves(params), jax.tree_util.tree_leaves(want), strict=True))
        if not ok:
            raise ValueError(f"{which}: does not match these networks' parameters "
                             f"(obs {self.obs_shape}, action {self.action_dim})")

    def actor_preactivation(self, params: Params, obs: jax.Array) -> jax.Array:
        """The actor's output before its tanh, [B, action_dim] (unbounded)."""
        h = self.trunk.apply(params["trunk"], obs)
        return self.actor_head.apply(params["head"], h)

    def actor(self, params: Params, obs: jax.Array) -> jax.Array:
        """Actions [B, action_dim] in [-1, 1] (tanh of the preactivation)."""
        return jnp.tanh(self.actor_preactivation(params, obs))

    def features(self, params: Params, obs: jax.Array) -> jax.Array:
        return self.trunk.apply(params["trunk"], obs)

    def q_logit_from_features(self, params: Params, h: jax.Array, a: jax.Array) -> jax.Array:
        chex.assert_equal(h.shape[:-1], a.shape[:-1])
        return self.critic_head.apply(params["head"], h, a)[..., 0]

    def output(self, logit: jax.Array) -> jax.Array:
        """Map the head's raw output to Q (sigmoid for probabilities, identity for values)."""
        return jax.nn.sigmoid(logit) if self.critic_output == "probability" else logit

    def q_from_features(self, params: Params, h: jax.Array, a: jax.Array) -> jax.Array:
        return self.output(self.q_logit_from_features(params, h, a))

    def critic(self, params: Params, obs: jax.Array, a: jax.Array) -> jax.Array:
        return self.q_from_features(params, self.features(params, obs), a)

    def head_pre(self, params: Params, h: jax.Array) -> jax.Array:
        return self.critic_head.apply(params["head"], h, method=CriticHead.pre)

    def q_from_pre(self, params: Params, z: jax.Array, a: jax.Array) -> jax.Array:
        """z [..., H1] broadcasts against a [..., d] (one state's z for K actions)."""
        logit = self.critic_head.apply(params["head"], z, a, method=CriticHead.post)
        return self.output(logit[..., 0])


@functools.lru_cache(maxsize=64)
def _abstract_params(nets: Networks) -> tuple[Any, Any]:
    """Shapes of (actor, critic) params, by abstract evaluation (cached per Networks)."""
    return jax.eval_shape(nets.init, jax.random.PRNGKey(0))


def make_networks(config: NetworkConfig, obs_shape: Sequence[int], action_dim: int,
                  critic_output: str = "probability") -> Networks:
    """Build the paper's networks for images [S, S, C] (conv trunk) or vectors [D] (no trunk)."""
    config.validate()
    if critic_output not in ("probability", "value"):
        raise ValueError(f"critic_output must be 'probability' or 'value', got {critic_output!r}")
    if action_dim < 1:
        raise ValueError(f"action_dim must be >= 1, got {action_dim}")
    obs_shape = tuple(int(s) for s in obs_shape)
    dtype = jnp.bfloat16 if config.compute_dtype == "bfloat16" else jnp.float32
    if len(obs_shape) == 3:
        trunk: nn.Module = ConvTrunk(config.channels, config.kernels, config.stride, dtype,
                                     config.conv_grad)
    elif len(obs_shape) == 1:
        trunk = FlatTrunk()
    else:
        raise ValueError(f"obs_shape must be [S, S, C] or [D], got {obs_shape}")
    example = jnp.zeros((1, *obs_shape), jnp.uint8 if len(obs_shape) == 3 else jnp.float32)
    feature_dim = int(jax.eval_shape(lambda: trunk.init_with_output(
        jax.random.PRNGKey(0), example)[0]).shape[-1])
    return Networks(config=config, obs_shape=obs_shape, action_dim=action_dim,
                    critic_output=critic_output, trunk=trunk,
                    actor_head=MLPHead(config.hidden, action_dim, dtype),
                    critic_head=CriticHead(tuple(config.hidden), feature_dim, action_dim, dtype))


def param_count(params: Params) -> int:
    """Number of scalars in a parameter pytree."""
    return sum(int(x.size) for x in jax.tree_util.tree_leaves(params))
