"""Shift augmentation that respects the action: the image moved by whole pixels, the grasp
moved by the same metric offset (`DDPGConfig.actor_shift_m`, `critic_shift_m`, in metres,
rounded to whole pixels by `shift_pixels`; not in the paper).

The camera looks straight down (`wce_mjx.render`), so moving the image content by (dr, dc)
whole pixels is, for everything on the table plane, exactly moving the world by
(dx, dy) = (dc, -dr) * PIXEL metres, PIXEL = 2 h tan(fovy / 2) / S (row 0 is the +y side,
column 0 the -x side). For a point at height z the same pixel shift is a world move of
(h - z) / h of that: at the defaults (h = 1 m) a block top 5 cm up moves 5% less than the
table, i.e. 3.3 mm for the CPU check's largest shift of 5 px (1.33 cm each): well inside
the gripper's 8.5 cm opening. The pixels uncovered at the border are filled with the empty
table's pixel (`table_pixel`; the table is one colour under the renderer's directional
lights, depth 0).

`random_shifts` keeps the block in the workspace: the block's footprint (pixels with depth
> 0) moves only by shifts that keep its centroid, read on the table plane, inside the
workspace square, and (with `keep_action`) the shifted action inside [-1, 1]; shift 0 is
always allowed. Shifts are uniform over the allowed whole pixels within [-max_px, max_px],
drawn per sample and axis.

All functions are pure and traceable (obs [B, S, S, C] uint8, action [B, 3]).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from wce_mjx import render
from wce_mjx.config import CameraConfig, EnvConfig


def shift_pixels(max_m: float, cam: CameraConfig) -> int:
    """The largest shift in whole pixels for a largest shift of max_m metres (rounded)."""
    return int(round(max_m / cam.pixel_m))


def table_pixel(cam: CameraConfig) -> np.ndarray:
    """uint8[4]: the observation of an empty table pixel: TABLE_RGB under the renderer's
    lights at the table's normal, depth 0 (a host constant, as `render.render_boxes`
    colours the table; the camera does not change it)."""
    del cam  # the table's pixel is the same for every camera
    shade = render.face_shade((0.0, 0.0, 1.0))
    rgb = np.round(np.clip(np.asarray(render.TABLE_RGB, np.float32) * np.float32(shade),
                           0.0, 1.0) * 255.0)
    return np.array([*rgb, 0], np.uint8)


@functools.partial(jax.jit, static_argnames=("max_px",))
def shift_images(obs: jax.Array, shifts: jax.Array, max_px: int, fill: np.ndarray) -> jax.Array:
    """Images [B, S, S, C] with their content moved down by shifts[:, 0] rows and right by
    shifts[:, 1] columns (int32 [B, 2], each in [-max_px, max_px]); uncovered pixels = fill."""
    s, c = obs.shape[-3], obs.shape[-1]
    m = int(max_px)
    canvas = jnp.broadcast_to(jnp.asarray(fill, obs.dtype), (s + 2 * m, s + 2 * m, c))

    def one(img: jax.Array, sh: jax.Array) -> jax.Array:
        padded = jax.lax.dynamic_update_slice(canvas, img, (m, m, 0))
        return jax.lax.dynamic_slice(padded, (m - sh[0], m - sh[1], 0), (s, s, c))

    return jax.vmap(one)(obs, shifts)


@functools.partial(jax.jit, static_argnames=("env",))
def shift_actions(action: jax.Array, shifts: jax.Array, env: EnvConfig) -> jax.Array:
    """Actions [B, d] moved by the metric offset of pixel shifts [B, 2] (rows down, columns
    right): x += dc * PIXEL, y -= dr * PIXEL, in action units (/ workspace_half); the other
    coordinates unchanged."""
    per = env.camera.pixel_m / env.workspace_half
    d = jnp.stack([shifts[:, 1] * per, -shifts[:, 0] * per], axis=-1).astype(action.dtype)
    return action.at[:, :2].add(d)


def block_centroid(obs: jax.Array, env: EnvConfig) -> tuple[jax.Array, jax.Array]:
    """The block footprint's centroid (x, y) [B, 2] (m, read on the table plane) from the
    depth channel (last) of obs [B, S, S, C], and whether any pixel has depth > 0 [B]."""
    s = obs.shape[-3]
    mask = (obs[..., -1] > 0).astype(jnp.float32)  # [B, S, S]
    n = jnp.sum(mask, axis=(1, 2))
    idx = jnp.arange(s, dtype=jnp.float32)
    row = jnp.sum(mask * idx[None, :, None], axis=(1, 2)) / jnp.maximum(n, 1.0)
    col = jnp.sum(mask * idx[None, None, :], axis=(1, 2)) / jnp.maximum(n, 1.0)
    p = env.camera.pixel_m
    x = (col + 0.5 - s / 2) * p
    y = (s / 2 - row - 0.5) * p
    return jnp.stack([x, y], axis=-1), n > 0


@functools.partial(jax.jit, static_argnames=("max_px", "env", "keep_action"))
def random_shifts(key: jax.Array, obs: jax.Array, action: jax.Array, max_px: int,
                  env: EnvConfig, keep_action: bool = True) -> jax.Array:
    """Pixel shifts int32 [B, 2] (rows down, columns right), uniform over the whole pixels in
    [-max_px, max_px] that keep the block's centroid in the workspace and (keep_action) the
    shifted action's x, y in [-1, 1]; 0 is always allowed (module docstring)."""
    p = env.camera.pixel_m
    w = env.workspace_half
    xy, seen = block_centroid(obs, env)
    # columns: x' = x + dc p; rows: y' = y - dr p
    lo_c = jnp.ceil((-w - xy[:, 0]) / p)
    hi_c = jnp.floor((w - xy[:, 0]) / p)
    lo_r = jnp.ceil((xy[:, 1] - w) / p)
    hi_r = jnp.floor((xy[:, 1] + w) / p)
    if keep_action:
        per = p / w
        lo_c = jnp.maximum(lo_c, jnp.ceil((-1.0 - action[:, 0]) / per))
        hi_c = jnp.minimum(hi_c, jnp.floor((1.0 - action[:, 0]) / per))
        lo_r = jnp.maximum(lo_r, jnp.ceil((action[:, 1] - 1.0) / per))
        hi_r = jnp.minimum(hi_r, jnp.floor((action[:, 1] + 1.0) / per))
    lo = jnp.stack([lo_r, lo_c], axis=-1)
    hi = jnp.stack([hi_r, hi_c], axis=-1)
    lo = jnp.where(seen[:, None], jnp.clip(lo, -max_px, 0), 0.0)  # 0 is always allowed
    hi = jnp.where(seen[:, None], jnp.clip(hi, 0, max_px), 0.0)
    u = jax.random.uniform(key, lo.shape)
    return jnp.minimum(lo + jnp.floor(u * (hi - lo + 1)), hi).astype(jnp.int32)


@functools.partial(jax.jit, static_argnames=("max_px", "env", "keep_action"))
def augment(key: jax.Array, obs: jax.Array, action: jax.Array, max_px: int, env: EnvConfig,
            keep_action: bool = True) -> tuple[jax.Array, jax.Array]:
    """(obs, action) [B, ...] shifted together by `random_shifts`: the same grasp of the same
    block, elsewhere on the table."""
    shifts = random_shifts(key, obs, action, max_px, env, keep_action)
    return (shift_images(obs, shifts, max_px, table_pixel(env.camera)),
            shift_actions(action, shifts, env))
