"""The overhead RGB-D camera, rendered in JAX by analytic ray casting (no rasteriser, no GL).

Camera geometry (`camera_rays`)
    A pinhole at (0, 0, cam.height) m looking straight down (-z) at the table centre, square
    image of S = cam.image_size pixels, full field of view cam.fovy_deg both ways. Row 0 is the
    image top = the +y side of the world, column 0 the -x side (image right = +x, image up = +y,
    i.e. a MuJoCo camera with identity orientation). The ray of pixel (row i, column j) goes
    through the pixel centre:
        u = (2 (j + 0.5) / S - 1) tan(fovy / 2),  v = (1 - 2 (i + 0.5) / S) tan(fovy / 2),
        dir = (u, v, -1) / |(u, v, -1)|.
    A point (x, y, z) projects to column S (x / (height - z) / tan(fovy / 2) + 1) / 2 - 0.5
    (`project`). With the defaults (1.0 m, 40 deg) the view of the table is a square of half
    width 0.364 m; a 30 cm block (I6) with its COM at a workspace corner (0.15, 0.15) and its top
    10 cm above the table reaches at most 0.302 m / 0.9 = 0.336 m: every block is in view
    anywhere in the workspace (tests/test_render.py checks all 18 blocks' corners).

What is rendered (`render_boxes`)
    K oriented boxes (a block's cubes; slot count static, typically 6) and the table, the plane
    z = 0 with half size TABLE_HALF = 0.5 m (as MuJoCo's plane geom: seen from above only).
    Nothing else: the gripper is out of view by construction. Per pixel and box the slab method
    runs in the box's local frame (ray origin and direction rotated by the box matrix, all
    elementwise, no gathers, no matmul), the nearest hit with t >= 0 wins, ties go to the lower
    index with the table first, as in `mujoco.mj_ray`. The depth is the ray distance in metres
    and agrees with `mj_ray` (same origin and direction, the gripper's geom group excluded) to
    ~1e-6 m on every pixel in tests/test_render.py (tolerance 1e-4 m). The camera must lie
    outside every box (a box containing the camera is not drawn).
    Optionally P convex polytopes (convex parts of mesh objects; slot count static), each
    given as F world-frame half-space planes (nx, ny, nz, d), unit outward normal n, a point x
    inside iff n . x <= d for all F rows (`hull_planes`, `place_hulls`; rows (0, 0, 0, 1) pad
    a hull to F, `pad_planes`). Per pixel and hull: t_enter = max of (d - n . o) / (n . dir)
    over planes facing the ray, t_exit = min over the others, a parallel plane rejects the ray
    iff o lies outside it; hit iff t_enter <= t_exit and t_enter >= 0, shaded by the entering
    plane's normal, coloured as a block. Tie order over everything: table, boxes 0 .. K - 1,
    hulls 0 .. P - 1 (`geom` = K + p for hull p). Same camera rule: it must lie outside every
    hull.

Shading
    Lambert with an oblique key light KEY_LIGHT (from +x, -y, above, weight 0.6), a weaker fill
    light FILL_LIGHT (from +x, +y, above, weight 0.3) and ambient 0.25: the top face and the
    four side faces of an axis-aligned box get five different intensities (0.90 top, 0.67 +x,
    0.55 -y, 0.40 +y, 0.25 -x). The block is BLOCK_RGB, the table TABLE_RGB, the background
    (no hit; not reached with the defaults) black. No shadows.

Depth channel (`observation`)
    uint8 gray-scale: the height above the table of the surface seen, from the z-depth along the
    optical axis (z = depth * cos(angle to the axis), height = cam.height - z), mapped linearly
    0 .. cam.depth_range m -> 0 .. 255 (higher = brighter), rounded, clipped. With the default
    0.15 m: table = 0, a 5 cm cube's top = round(255 * 0.05 / 0.15) = 85, a 10 cm block's
    top = 170; one gray level is 0.59 mm. No hit (inf) maps to 0.

Batching: every function here renders one world; `jax.vmap` over a leading world axis of the
box (and hull) arrays (see bench/camera.py for throughput). All float32.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import chex
import jax
import jax.numpy as jnp
import numpy as np
import trimesh

from wce_mjx.config import CameraConfig

TABLE_HALF = 0.5  # m, half size of the table plane (as the MJCF plane "0.5 0.5")
BLOCK_RGB = (0.85, 0.25, 0.2)  # linear 0..1
TABLE_RGB = (0.6, 0.6, 0.6)
BACKGROUND_RGB = (0.0, 0.0, 0.0)
AMBIENT = 0.25
KEY_LIGHT = (0.5, -0.5, 0.7)  # direction towards the light (normalised below), weight KEY_W
KEY_W = 0.6
FILL_LIGHT = (0.4, 0.5, 0.75)
FILL_W = 0.3
DEFAULT_CAMERA = CameraConfig()  # the paper's 128 x 128 camera
TABLE_ID = -1  # `geom` value where the table is hit
NO_HIT = -2  # `geom` value where nothing is hit


def _unit(v: tuple[float, float, float]) -> np.ndarray:
    a = np.asarray(v, np.float64)
    return a / np.linalg.norm(a)


def _validate_cam(cam: CameraConfig) -> None:
    if not isinstance(cam, CameraConfig):
        raise ValueError(f"cam: expected a CameraConfig, got {type(cam).__name__}")
    cam.validate("cam")


@functools.lru_cache(maxsize=16)
def _rays64(cam: CameraConfig) -> tuple[np.ndarray, np.ndarray]:
    s = cam.image_size
    t = np.tan(np.deg2rad(cam.fovy_deg) / 2.0)
    c = (2.0 * (np.arange(s) + 0.5) / s - 1.0) * t  # -x .. +x
    u = np.broadcast_to(c[None, :], (s, s))
    v = np.broadcast_to(-c[:, None], (s, s))  # row 0 = +y
    d = np.stack([u, v, -np.ones((s, s))], axis=-1)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    origin = np.array([0.0, 0.0, cam.height])
    return origin, d


def camera_rays(cam: CameraConfig = DEFAULT_CAMERA) -> tuple[np.ndarray, np.ndarray]:
    """The camera's rays: origin float32[3] (m) and unit directions float32[S, S, 3].

    Row 0 is the image top (+y side of the world), column 0 the -x side. Cached per config.
    """
    _validate_cam(cam)
    origin, d = _rays64(cam)
    return origin.astype(np.float32), d.astype(np.float32)


def project(points: np.ndarray, cam: CameraConfig = DEFAULT_CAMERA) -> np.ndarray:
    """Pixel coordinates (row, col), float[..., 2], of world points float[..., 3] (m).

    Pixel (i, j) covers rows [i - 0.5, i + 0.5) around its centre; a point is in the image when
    both coordinates lie in [-0.5, S - 0.5]. Points must be below the camera.
    """
    _validate_cam(cam)
    p = np.asarray(points, np.float64)
    if p.shape[-1:] != (3,):
        raise ValueError(f"points: last axis must be 3, got shape {p.shape}")
    if np.any(p[..., 2] >= cam.height):
        raise ValueError("points: every point must lie below the camera (z < cam.height)")
    return _pixel_coords(p[..., 0], p[..., 1], cam.height - p[..., 2], cam, np)


def _pixel_coords(x: Any, y: Any, dz: Any, cam: CameraConfig, xp: Any) -> Any:
    """(row, col) [..., 2] of points (x, y) m at depth dz m below the camera; xp: np or jnp."""
    s = cam.image_size
    t = math.tan(math.radians(cam.fovy_deg) / 2.0)
    col = s * (x / dz / t + 1.0) / 2.0 - 0.5
    row = s * (1.0 - y / dz / t) / 2.0 - 0.5
    return xp.stack([row, col], axis=-1)


def image_coords(xy: jax.Array, z: float, cam: CameraConfig = DEFAULT_CAMERA) -> jax.Array:
    """`project` in JAX for points (x, y) f32[..., 2] (m) on the plane at height z (m):
    (row, col) f32[..., 2] (traceable and differentiable in xy)."""
    if not 0 <= z < cam.height:
        raise ValueError(f"z: must lie in [0, cam.height = {cam.height}) m, got {z}")
    xy = jnp.asarray(xy, jnp.float32)
    return _pixel_coords(xy[..., 0], xy[..., 1], cam.height - z, cam, jnp)


def _check_shape(name: str, x: jax.Array, shape: tuple[int, ...]) -> None:
    try:
        chex.assert_shape(x, shape)
    except AssertionError as e:
        raise ValueError(f"{name}: expected shape {shape}, got {jnp.shape(x)}") from e


def _lights() -> np.ndarray:
    """Unit directions towards the key and the fill light, float64[2, 3]."""
    return np.stack([_unit(KEY_LIGHT), _unit(FILL_LIGHT)])


def _shade_of_normals(n: jax.Array) -> jax.Array:
    """Lambert shade (ambient + key + fill) of unit world normals f32[..., 3] -> f32[...]."""
    nl = jnp.maximum(jnp.einsum("...j,lj->...l", n, jnp.asarray(_lights(), jnp.float32)), 0.0)
    return AMBIENT + KEY_W * nl[..., 0] + FILL_W * nl[..., 1]


def face_shade(normal: tuple[float, float, float]) -> float:
    """The shade (0..1 multiplier of the surface colour) of a face with this world normal."""
    nl = np.maximum(_lights() @ _unit(normal), 0.0)
    return float(AMBIENT + KEY_W * nl[0] + FILL_W * nl[1])


def hull_planes(vertices: np.ndarray) -> np.ndarray:
    """Planes float32[F, 4] (nx, ny, nz, d) of the convex hull of points float[V, 3] (m).

    n is the unit outward normal, a point x is inside iff n . x <= d for every row; coplanar
    triangles of the hull are merged into one plane (a cube gives 6 rows). Host-side (numpy).
    """
    v = np.asarray(vertices, np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"vertices: expected shape (V, 3), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("vertices: must be finite")
    if v.shape[0] < 4:
        raise ValueError(f"vertices: need >= 4 non-coplanar points, got {v.shape[0]} points")
    c = v - v.mean(axis=0)
    sv = np.linalg.svd(c, compute_uv=False)
    if sv[2] <= 1e-9 * max(sv[0], 1e-300):
        raise ValueError("vertices: need >= 4 non-coplanar points (all points are coplanar "
                         f"or collinear: singular values {sv})")
    hull = trimesh.convex.convex_hull(v)
    normals, offsets = [], []
    in_facet = np.zeros(len(hull.faces), bool)
    for faces, n in zip(hull.facets, hull.facets_normal, strict=True):
        in_facet[faces] = True
        normals.append(n)
        offsets.append(hull.vertices[hull.faces[faces].reshape(-1)] @ n)
    for f in np.flatnonzero(~in_facet):
        n = hull.face_normals[f]
        normals.append(n)
        offsets.append(hull.vertices[hull.faces[f]] @ n)
    n = np.asarray(normals, np.float64)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    d = np.array([o.max() for o in offsets])
    # merge what the facet grouping left split (coplanar up to rounding)
    keep: list[int] = []
    scale = float(np.abs(v).max())
    for i in range(len(n)):
        if not any(n[i] @ n[j] > 1 - 1e-9 and abs(d[i] - d[j]) <= 1e-9 * scale for j in keep):
            keep.append(i)
    n, d = n[keep], d[keep]
    d = np.maximum(d, (v @ n.T).max(axis=0))  # every input point inside its own hull
    return np.concatenate([n, d[:, None]], axis=1).astype(np.float32)


def pad_planes(planes: np.ndarray, f: int) -> np.ndarray:
    """Pad planes float32[F0, 4] to float32[f, 4] with rows (0, 0, 0, 1), which every ray
    satisfies (they never clip a ray nor become the entering face)."""
    p = np.asarray(planes, np.float32)
    if p.ndim != 2 or p.shape[1] != 4:
        raise ValueError(f"planes: expected shape (F0, 4), got {p.shape}")
    if p.shape[0] > f:
        raise ValueError(f"planes: {p.shape[0]} rows do not fit in f = {f}")
    pad = np.tile(np.array([[0.0, 0.0, 0.0, 1.0]], np.float32), (f - p.shape[0], 1))
    return np.concatenate([p, pad], axis=0)


def render_boxes(box_pos: jax.Array, box_mat: jax.Array, box_half: jax.Array,
                 box_valid: jax.Array, cam: CameraConfig = DEFAULT_CAMERA,
                 hull_planes: jax.Array | None = None,
                 hull_valid: jax.Array | None = None) -> dict[str, jax.Array]:
    """Ray-cast K boxes, optionally P convex hulls, and the table for one world.

    Args:
      box_pos: f32[K, 3] box centres in the world frame, m.
      box_mat: f32[K, 3, 3] world rotations, columns = the box's local axes.
      box_half: f32[K, 3] half sizes, m (> 0).
      box_valid: bool[K]; invalid boxes are not drawn.
      cam: the camera (static).
      hull_planes: optional f32[P, F, 4] world-frame planes (nx, ny, nz, d) of P convex
        polytopes (see `hull_planes`, `pad_planes`, `place_hulls`); given with hull_valid.
      hull_valid: optional bool[P]; invalid hulls are not drawn.
    Returns:
      dict(rgb=uint8[S, S, 3], depth=f32[S, S] ray distance in m (inf where nothing is hit),
           geom=int32[S, S] index of the box hit, K + p for hull p, TABLE_ID (-1) for the
           table, NO_HIT (-2)).
    Traced values are not checked: a non-positive half size draws nothing for that box (or a
    degenerate slab), NaN positions draw nothing. Nor are planes: an empty intersection draws
    nothing, an unbounded one an unbounded region, a non-unit normal a wrong shade.
    """
    _validate_cam(cam)
    k = int(jnp.shape(box_pos)[0]) if jnp.ndim(box_pos) >= 1 else 0
    if k < 1:
        raise ValueError(f"box_pos: expected shape (K, 3) with K >= 1, got {jnp.shape(box_pos)}")
    _check_shape("box_pos", box_pos, (k, 3))
    _check_shape("box_mat", box_mat, (k, 3, 3))
    _check_shape("box_half", box_half, (k, 3))
    _check_shape("box_valid", box_valid, (k,))
    if (hull_planes is None) != (hull_valid is None):
        raise ValueError("hull_planes and hull_valid: give both or neither")
    if hull_planes is not None:
        shp = jnp.shape(hull_planes)
        if len(shp) != 3 or shp[0] < 1 or shp[1] < 1:
            raise ValueError(f"hull_planes: expected shape (P, F, 4) with P, F >= 1, got {shp}")
        n_hull, n_face = int(shp[0]), int(shp[1])
        _check_shape("hull_planes", hull_planes, (n_hull, n_face, 4))
        _check_shape("hull_valid", hull_valid, (n_hull,))

    box_pos = jnp.asarray(box_pos, jnp.float32)
    box_mat = jnp.asarray(box_mat, jnp.float32)
    box_half = jnp.asarray(box_half, jnp.float32)
    box_valid = jnp.asarray(box_valid, bool)

    origin64, dirs64 = _rays64(cam)
    dirs = dirs64.astype(np.float32)
    dx, dy, dz = (jnp.asarray(dirs[..., a]) for a in range(3))  # [S, S] constants

    # Table: fixed camera and plane, so its distance and hit mask are constants.
    t_tab = origin64[2] / -dirs64[..., 2]
    on_tab = (np.abs(t_tab * dirs64[..., 0]) <= TABLE_HALF) & (
        np.abs(t_tab * dirs64[..., 1]) <= TABLE_HALF)
    best_t = jnp.asarray(np.where(on_tab, t_tab, np.inf).astype(np.float32))
    best_id = jnp.asarray(np.where(on_tab, TABLE_ID, NO_HIT).astype(np.int32))
    best_shade = jnp.zeros_like(best_t)

    # Per box (tiny): ray origin in the box frame, and the shade of each of its 6 faces.
    origin = jnp.asarray(origin64, jnp.float32)
    o_loc = jnp.einsum("kja,kj->ka", box_mat, origin[None, :] - box_pos)  # R^T (o - p)
    axes = jnp.swapaxes(box_mat, 1, 2)  # [K, a, 3]: world direction of local axis a
    shade_pos = _shade_of_normals(axes)  # [K, 3] shade of the +a face
    shade_neg = _shade_of_normals(-axes)  # [K, 3] shade of the -a face

    for b in range(k):  # static unroll over box slots: one elementwise fusion over pixels
        near, far, shade = [], [], []
        for a in range(3):
            r = box_mat[b, :, a]
            d_a = dx * r[0] + dy * r[1] + dz * r[2]  # ray direction along local axis a
            inv = 1.0 / d_a
            t1 = (-box_half[b, a] - o_loc[b, a]) * inv
            t2 = (box_half[b, a] - o_loc[b, a]) * inv
            near.append(jnp.minimum(t1, t2))
            far.append(jnp.maximum(t1, t2))
            # a ray travelling towards -a enters through the +a face
            shade.append(jnp.where(d_a < 0, shade_pos[b, a], shade_neg[b, a]))
        t_near = jnp.maximum(jnp.maximum(near[0], near[1]), near[2])
        t_far = jnp.minimum(jnp.minimum(far[0], far[1]), far[2])
        hit_shade = jnp.where(near[0] == t_near, shade[0],
                               jnp.where(near[1] == t_near, shade[1], shade[2]))
        hit = box_valid[b] & (t_near <= t_far) & (t_near >= 0) & (t_near < best_t)
        best_t = jnp.where(hit, t_near, best_t)
        best_id = jnp.where(hit, b, best_id)
        best_shade = jnp.where(hit, hit_shade, best_shade)

    if hull_planes is not None:
        planes = jnp.asarray(hull_planes, jnp.float32)
        hull_valid = jnp.asarray(hull_valid, bool)
        # Per plane (tiny): d - n . o and the shade of the face.
        num = planes[..., 3] - jnp.einsum("pfj,j->pf", planes[..., :3], origin)  # [P, F]
        shade_f = _shade_of_normals(planes[..., :3])  # [P, F]
        for p in range(n_hull):  # static unroll over hulls and planes: elementwise over pixels
            t_in = jnp.full_like(best_t, -jnp.inf)
            t_out = jnp.full_like(best_t, jnp.inf)
            inside = jnp.ones(best_t.shape, bool)  # not rejected by a parallel plane
            hit_shade = jnp.zeros_like(best_t)
            for f in range(n_face):
                nrm = planes[p, f, :3]
                den = dx * nrm[0] + dy * nrm[1] + dz * nrm[2]
                t = num[p, f] / jnp.where(den == 0, 1.0, den)
                enter = (den < 0) & (t > t_in)  # strict: the first plane attaining the max
                t_in = jnp.where(enter, t, t_in)
                hit_shade = jnp.where(enter, shade_f[p, f], hit_shade)
                t_out = jnp.where(den > 0, jnp.minimum(t_out, t), t_out)
                inside = inside & ((den != 0) | (num[p, f] >= 0))
            hit = (hull_valid[p] & inside & (t_in <= t_out) & (t_in >= 0) & (t_in < best_t))
            best_t = jnp.where(hit, t_in, best_t)
            best_id = jnp.where(hit, k + p, best_id)
            best_shade = jnp.where(hit, hit_shade, best_shade)

    tab_shade = face_shade((0.0, 0.0, 1.0))
    chans = []
    for c in range(3):
        col = jnp.where(best_id >= 0, BLOCK_RGB[c] * best_shade,
                        jnp.where(best_id == TABLE_ID, TABLE_RGB[c] * tab_shade,
                                  BACKGROUND_RGB[c]))
        chans.append(jnp.round(jnp.clip(col, 0.0, 1.0) * 255.0).astype(jnp.uint8))
    rgb = jnp.stack(chans, axis=-1)
    return {"rgb": rgb, "depth": best_t, "geom": best_id}


def depth_to_uint8(depth_m: jax.Array, cam: CameraConfig = DEFAULT_CAMERA) -> jax.Array:
    """Gray-scale depth uint8[S, S] from ray distances f32[S, S] (m): height above the table
    (cam.height - z-depth along the optical axis) 0 .. cam.depth_range -> 0 .. 255."""
    _validate_cam(cam)
    s = cam.image_size
    _check_shape("depth_m", depth_m, (s, s))
    _, dirs64 = _rays64(cam)
    cos_axis = jnp.asarray((-dirs64[..., 2]).astype(np.float32))
    height = cam.height - jnp.asarray(depth_m, jnp.float32) * cos_axis  # inf -> -inf -> 0
    scaled = jnp.clip(height * (255.0 / cam.depth_range), 0.0, 255.0)
    return jnp.round(scaled).astype(jnp.uint8)


def observation(rgb: jax.Array, depth_m: jax.Array,
                cam: CameraConfig = DEFAULT_CAMERA) -> jax.Array:
    """The agent's observation uint8[S, S, 4]: RGB, then the gray-scale depth (see module doc).

    Args:
      rgb: uint8[S, S, 3] from `render_boxes`.
      depth_m: f32[S, S] ray distances in m from `render_boxes` (inf = nothing hit -> 0).
    """
    _validate_cam(cam)
    s = cam.image_size
    _check_shape("rgb", rgb, (s, s, 3))
    d = depth_to_uint8(depth_m, cam)
    rgb = jnp.asarray(rgb, jnp.uint8)
    # Pack the 4 channels into one uint32 per pixel (little-endian: byte 0 = R) and reinterpret
    # it as 4 bytes. A concatenate over the channel axis instead made XLA's fused loop redo the
    # ray cast for every channel (CPU: 9 ms instead of 0.5 ms per 128 x 128 frame).
    u = lambda x: x.astype(jnp.uint32)
    packed = u(rgb[..., 0]) | (u(rgb[..., 1]) << 8) | (u(rgb[..., 2]) << 16) | (u(d) << 24)
    return jax.lax.bitcast_convert_type(packed, jnp.uint8)


def render_observation(box_pos: jax.Array, box_mat: jax.Array, box_half: jax.Array,
                       box_valid: jax.Array, cam: CameraConfig = DEFAULT_CAMERA,
                       hull_planes: jax.Array | None = None,
                       hull_valid: jax.Array | None = None) -> jax.Array:
    """`observation` of `render_boxes`: uint8[S, S, 4] for one world (vmap for a batch)."""
    out = render_boxes(box_pos, box_mat, box_half, box_valid, cam, hull_planes, hull_valid)
    return observation(out["rgb"], out["depth"], cam)


def yaw_matrix(yaw: jax.Array) -> jax.Array:
    """Rotation about z, f32[..., 3, 3] from yaw f32[...] (rad)."""
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    z, o = jnp.zeros_like(c), jnp.ones_like(c)
    return jnp.stack([jnp.stack([c, -s, z], -1), jnp.stack([s, c, z], -1),
                      jnp.stack([z, z, o], -1)], -2)


def place_boxes(cube_pos: jax.Array, pose: jax.Array,
                com_height: jax.Array) -> tuple[jax.Array, jax.Array]:
    """World centres f32[K, 3] and rotations f32[K, 3, 3] of a block's cubes.

    Args:
      cube_pos: f32[K, 3] cube centres in the block frame (COM origin), m.
      pose: f32[3] block (x, y, yaw) on the table (m, m, rad).
      com_height: f32[] height of the COM above the table, m.
    """
    k = int(jnp.shape(cube_pos)[0])
    _check_shape("cube_pos", cube_pos, (k, 3))
    _check_shape("pose", pose, (3,))
    pose = jnp.asarray(pose, jnp.float32)
    rot = yaw_matrix(pose[2])
    com = jnp.stack([pose[0], pose[1], jnp.asarray(com_height, jnp.float32)])
    pos = com[None, :] + jnp.asarray(cube_pos, jnp.float32) @ rot.T
    return pos, jnp.broadcast_to(rot, (k, 3, 3))



def place_hulls(planes: jax.Array, pose: jax.Array, com_height: jax.Array) -> jax.Array:
    """World planes f32[P, F, 4] of a block's convex parts.

    Args:
      planes: f32[P, F, 4] planes (nx, ny, nz, d) in the block frame (COM origin), as
        `hull_planes`; padding rows (0, 0, 0, 1) stay (0, 0, 0, 1).
      pose: f32[3] block (x, y, yaw) on the table (m, m, rad).
      com_height: f32[] height of the COM above the table, m.
    """
    shp = jnp.shape(planes)
    if len(shp) != 3:
        raise ValueError(f"planes: expected shape (P, F, 4), got {shp}")
    _check_shape("planes", planes, (int(shp[0]), int(shp[1]), 4))
    _check_shape("pose", pose, (3,))
    planes = jnp.asarray(planes, jnp.float32)
    pose = jnp.asarray(pose, jnp.float32)
    rot = yaw_matrix(pose[2])
    com = jnp.stack([pose[0], pose[1], jnp.asarray(com_height, jnp.float32)])
    n_w = jnp.einsum("ij,pfj->pfi", rot, planes[..., :3])  # R n
    d_w = planes[..., 3] + jnp.einsum("pfi,i->pf", n_w, com)  # d + n_w . t
    return jnp.concatenate([n_w, d_w[..., None]], axis=-1)
