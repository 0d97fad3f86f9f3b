"""The networks' building blocks: flax modules (convolutions, trunks, heads) and the
grasp-aligned sampling of images and feature maps, all with plain-pytree parameters.

- `conv_same` / `Conv`: a SAME convolution whose gradients are written as canonical
  convolutions (`NetworkConfig.conv_grad = "explicit"`), with nn.Conv's parameters.
- Trunks, obs -> features: `ConvTrunk` (flattened conv features, optional CoordConv
  channels), `MapTrunk` (a conv feature map), `KeypointTrunk` (spatial-softmax keypoints in
  action coordinates), `FlatTrunk` (vectors as they are), `ImageInput` (the image itself).
- Heads: `MLPHead` (FC layers), and the critic heads with `pre(h)` (once per state) and
  `post(z, a)` (once per action): `CriticHead` (the action joins at the first FC layer),
  `GlimpseHead` (convs + FC on the grasp's crop of the image, `glimpse`), `PatchHead` (FC on
  the grasp's patch of a feature map).
- Where a grasp lies in the image: `action_coords`, `map_coords`, `grasp_points`, `bilinear`.

Images are uint8 [..., S, S, C] (NHWC), scaled to [0, 1] inside; actions are in [-1, 1]
(`EnvConfig.action_scale` to metres / radians); lengths in metres.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from typing import Any

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from wce_mjx import render
from wce_mjx.config import EnvConfig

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
    strides: Sequence[int]  # one per conv layer
    dtype: Any = jnp.float32
    conv_grad: str = "explicit"  # NetworkConfig.conv_grad
    coords: EnvConfig | None = None  # CoordConv: append action_coords(coords) as 2 channels

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        x = obs.astype(self.dtype) / jnp.asarray(255.0, self.dtype)
        if self.coords is not None:
            xy = jnp.asarray(action_coords(self.coords), self.dtype)
            x = jnp.concatenate([x, jnp.broadcast_to(xy, (*x.shape[:-1], 2))], axis=-1)
        for c, k, st in zip(self.channels, self.kernels, self.strides, strict=True):
            if self.conv_grad == "explicit":
                x = Conv(c, k, st, self.dtype)(x)
            else:
                x = nn.Conv(c, (k, k), strides=(st, st), padding="SAME",
                            dtype=self.dtype, param_dtype=jnp.float32)(x)
            x = nn.relu(x)
        return x.reshape(x.shape[:-3] + (-1,)).astype(jnp.float32)


def action_coords(env: EnvConfig) -> np.ndarray:
    """f32[S, S, 2]: the action coordinates (a0, a1) of the table point under each pixel
    centre (CoordConv channels; 0 at the table centre, +-1 at the workspace edges)."""
    origin, d = render.camera_rays(env.camera)  # the camera's own pixel rays
    xy = origin[:2] + d[..., :2] * (origin[2] / -d[..., 2:])  # where they meet the table
    return (xy / env.workspace_half).astype(np.float32)


def grasp_points(a: jax.Array, env: EnvConfig, n: int, side_m: float) -> jax.Array:
    """World (x, y) m of an n x n grid f32[..., n, n, 2] on a square of side_m metres centred
    on the grasp of actions a [..., 3] and turned with its yaw: rows run along the fingers'
    closing axis (the gripper's local y), columns across it (local x)."""
    pose = a.astype(jnp.float32) * jnp.asarray(env.action_scale(), jnp.float32)
    c, s = jnp.cos(pose[..., 2])[..., None, None], jnp.sin(pose[..., 2])[..., None, None]
    t = side_m * ((jnp.arange(n, dtype=jnp.float32) + 0.5) / n - 0.5)
    u, v = t[None, :], t[:, None]  # local x (columns), local y (rows)
    x = pose[..., 0, None, None] + c * u - s * v
    y = pose[..., 1, None, None] + s * u + c * v
    return jnp.stack([x, y], axis=-1)


def bilinear(img: jax.Array, rc: jax.Array) -> jax.Array:
    """img [H, W, C] (any dtype) sampled at (row, col) f32[..., 2] -> f32[..., C]; zero outside
    the image; differentiable in rc through the interpolation weights."""
    h, w = img.shape[:2]
    r0f, c0f = jnp.floor(rc[..., 0]), jnp.floor(rc[..., 1])
    fr, fc = (rc[..., 0] - r0f)[..., None], (rc[..., 1] - c0f)[..., None]
    r0, c0 = r0f.astype(jnp.int32), c0f.astype(jnp.int32)

    def at(r: jax.Array, c: jax.Array) -> jax.Array:
        inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
        v = img[jnp.clip(r, 0, h - 1), jnp.clip(c, 0, w - 1)].astype(jnp.float32)
        return v * inside[..., None]

    return ((at(r0, c0) * (1 - fc) + at(r0, c0 + 1) * fc) * (1 - fr)
            + (at(r0 + 1, c0) * (1 - fc) + at(r0 + 1, c0 + 1) * fc) * fr)


def _per_action(sample: Callable[[jax.Array, jax.Array], jax.Array], x: jax.Array,
                a: jax.Array, state_ndim: int) -> jax.Array:
    """sample(one state's x, one action [3]) over actions a [..., 3]: x has the same leading
    axes as a, or none (one state for every action, as in the search)."""
    lead = a.shape[:-1]
    flat = a.reshape((-1, a.shape[-1]))
    if x.ndim == state_ndim:
        out = jax.vmap(sample, in_axes=(None, 0))(x, flat)
    else:
        chex.assert_equal(x.shape[:-state_ndim], lead)
        out = jax.vmap(sample)(x.reshape((-1, *x.shape[-state_ndim:])), flat)
    return out.reshape((*lead, *out.shape[1:]))


def glimpse(obs: jax.Array, a: jax.Array, env: EnvConfig, crop_px: int, crop_m: float,
            crop_z: float) -> jax.Array:
    """The grasp-aligned crop: images [..., S, S, C] (uint8, or one [S, S, C] for all actions),
    actions [..., 3] -> f32[..., crop_px, crop_px, C] in [0, 1], sampled on the square of
    `grasp_points` projected into the camera from the plane at height crop_z."""
    def one(img: jax.Array, ai: jax.Array) -> jax.Array:
        rc = render.image_coords(grasp_points(ai, env, crop_px, crop_m), crop_z, env.camera)
        return bilinear(img, rc)

    return _per_action(one, obs, a, 3) / 255.0


class ImageInput(nn.Module):
    """The glimpse critic's 'trunk': the image itself, unchanged (no parameters)."""

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        return obs


class GlimpseHead(nn.Module):
    """Critic head on (images [..., S, S, C] or one [S, S, C], a [..., 3]) -> logit [..., 1]:
    the paper's conv stack (SAME, ReLU) on `glimpse`, flatten, FC hidden... with ReLU, linear.
    pre(h) is h (nothing is shared across actions but the image)."""

    env: EnvConfig
    crop_px: int
    crop_m: float
    crop_z: float
    channels: Sequence[int]
    kernels: Sequence[int]
    stride: int
    hidden: Sequence[int]
    dtype: Any = jnp.float32

    def setup(self) -> None:
        self.convs = [Conv(c, k, self.stride, self.dtype)
                      for c, k in zip(self.channels, self.kernels, strict=True)]
        self.mlp = MLPHead(self.hidden, 1, self.dtype)

    def pre(self, h: jax.Array) -> jax.Array:
        return h

    def post(self, z: jax.Array, a: jax.Array) -> jax.Array:
        x = glimpse(z, a, self.env, self.crop_px, self.crop_m, self.crop_z).astype(self.dtype)
        for conv in self.convs:
            x = nn.relu(conv(x))
        return self.mlp(x.reshape((*x.shape[:-3], -1)))

    def __call__(self, h: jax.Array, a: jax.Array) -> jax.Array:
        return self.post(h, a)


class MapTrunk(nn.Module):
    """uint8 [..., S, S, C] -> f32 [..., S', S', channels[-1]]: a fully convolutional trunk
    (SAME, ReLU), its own stride per layer; S' = S / prod(strides)."""

    channels: Sequence[int]
    kernels: Sequence[int]
    strides: Sequence[int]
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        x = obs.astype(self.dtype) / jnp.asarray(255.0, self.dtype)
        for c, k, st in zip(self.channels, self.kernels, self.strides, strict=True):
            x = nn.relu(Conv(c, k, st, self.dtype)(x))
        return x.astype(jnp.float32)


def map_coords(env: EnvConfig, stride: int) -> np.ndarray:
    """f32[S', S', 2]: action_coords averaged over each stride x stride block of pixels, i.e.
    at the centre of each cell of a feature map S' = S / stride (exact: an overhead pinhole
    maps the table plane affinely onto the image)."""
    xy = action_coords(env)
    s = xy.shape[0] // stride
    return xy[:s * stride, :s * stride].reshape(s, stride, s, stride, 2).mean(axis=(1, 3))


class KeypointTrunk(nn.Module):
    """uint8 [..., S, S, C] -> f32 [..., 2 * channels[-1]]: a spatial softmax (Levine et al.,
    2016) over each channel of a fully convolutional map (`MapTrunk`), read out as the
    expected action coordinates (a0, a1) of the table point under it: where each feature is,
    in the units the actor answers in. Each channel has a learned temperature."""

    env: EnvConfig
    channels: Sequence[int]
    kernels: Sequence[int]
    strides: Sequence[int]
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        fm = MapTrunk(self.channels, self.kernels, self.strides, self.dtype)(obs)
        h, w, c = fm.shape[-3:]
        xy = jnp.asarray(map_coords(self.env, math.prod(self.strides))[:h, :w].reshape(-1, 2))
        log_t = self.param("log_temperature", nn.initializers.zeros_init(), (c,), jnp.float32)
        p = jax.nn.softmax(fm.reshape((*fm.shape[:-3], h * w, c)) / jnp.exp(log_t), axis=-2)
        kp = jnp.einsum("...nc,nd->...cd", p, xy)  # [..., C, 2]
        return kp.reshape((*kp.shape[:-2], 2 * c))


class PatchHead(nn.Module):
    """Critic head on (feature maps [..., H, W, C] or one [H, W, C], a [..., 3]) -> logit
    [..., 1]: a patch_px x patch_px patch of the map on the grasp-aligned square (bilinear,
    map cell j ~ pixel (j + 0.5) * map_stride - 0.5), flatten, FC hidden... with ReLU, linear."""

    env: EnvConfig
    patch_px: int
    crop_m: float
    crop_z: float
    map_stride: int
    hidden: Sequence[int]
    dtype: Any = jnp.float32

    def setup(self) -> None:
        self.mlp = MLPHead(self.hidden, 1, self.dtype)

    def pre(self, h: jax.Array) -> jax.Array:
        return h

    def post(self, z: jax.Array, a: jax.Array) -> jax.Array:
        def one(fm: jax.Array, ai: jax.Array) -> jax.Array:
            pts = grasp_points(ai, self.env, self.patch_px, self.crop_m)
            rc = render.image_coords(pts, self.crop_z, self.env.camera)
            return bilinear(fm, (rc + 0.5) / self.map_stride - 0.5)

        x = _per_action(one, z, a, 3)
        return self.mlp(x.reshape((*x.shape[:-3], -1)).astype(self.dtype))

    def __call__(self, h: jax.Array, a: jax.Array) -> jax.Array:
        return self.post(h, a)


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
