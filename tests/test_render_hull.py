"""Convex polytopes (half-space planes) in the JAX camera (wce_mjx/render.py): a cube as a hull
renders as the same cube as a box, mesh geoms agree with `mujoco.mj_ray`, padding rows and
invalid hulls draw nothing, ties go to the lower index, bad shapes raise. 32 x 32 images."""

from __future__ import annotations

import functools
import itertools
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from wce_mjx import render
from wce_mjx.config import CameraConfig

CAM32 = CameraConfig(image_size=32)
K = 2  # box slots in every scene here
GRIPPER_GROUP = 3  # as tests/test_render.py: a geom group mj_ray excludes
DEPTH_TOL = 1e-4  # m, the project's requirement
SIGNS = np.array(list(itertools.product((-1, 1), repeat=3)), float)  # [8, 3]


@functools.cache
def _renderer(with_hulls: bool):
    return jax.jit(functools.partial(render.render_boxes, cam=CAM32)) if not with_hulls else (
        jax.jit(lambda p, m, h, v, hp, hv: render.render_boxes(p, m, h, v, CAM32, hp, hv)))


def _render(pos, mat, half, valid, planes=None, hvalid=None):
    f32 = lambda a: jnp.asarray(a, jnp.float32)
    args = [f32(pos), f32(mat), f32(half), jnp.asarray(valid, bool)]
    if planes is not None:
        args += [f32(planes), jnp.asarray(hvalid, bool)]
    out = _renderer(planes is not None)(*args)
    return {k: np.asarray(v) for k, v in out.items()}


def _no_boxes():
    return np.zeros((K, 3)), np.broadcast_to(np.eye(3), (K, 3, 3)), np.full((K, 3), 0.01), \
        np.zeros(K, bool)


def _prism(n_sides: int, radius: float, height: float, phase: float = 0.0) -> np.ndarray:
    """Vertices float[2 n, 3] of a right prism over a regular n-gon, centred on its COM."""
    a = phase + 2 * math.pi * np.arange(n_sides) / n_sides
    ring = np.stack([radius * np.cos(a), radius * np.sin(a)], 1)
    return np.concatenate([np.c_[ring, np.full(n_sides, -height / 2)],
                           np.c_[ring, np.full(n_sides, height / 2)]])


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


# ----------------------------------------------------------------------------- hull_planes

def test_hull_planes_of_a_cube_and_prisms():
    cube = 0.03 * SIGNS
    p = render.hull_planes(cube)
    assert p.shape == (6, 4) and p.dtype == np.float32
    np.testing.assert_allclose(np.sort(p[:, :3].reshape(-1)), np.sort(np.r_[np.eye(3), -np.eye(3)]
                                                                      .reshape(-1)), atol=1e-7)
    np.testing.assert_allclose(p[:, 3], 0.03, rtol=1e-6)
    assert render.hull_planes(_prism(16, 0.05, 0.08)).shape == (18, 4)
    assert render.hull_planes(_prism(3, 0.05, 0.04)).shape == (5, 4)
    # a generic point cloud: unit outward normals, every point inside, the hull's outside not
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(30, 3)) * 0.05
    p = render.hull_planes(pts).astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(p[:, :3], axis=1), 1.0, atol=1e-6)
    assert np.all(pts @ p[:, :3].T <= p[:, 3] + 1e-6)
    assert np.all((p[:, :3] @ pts.mean(0)) < p[:, 3] - 1e-3)  # centroid strictly inside
    far = pts.mean(0) + 2 * (pts[np.argmax(pts[:, 0])] - pts.mean(0))  # beyond a hull vertex
    assert np.any(p[:, :3] @ far > p[:, 3])
    # every plane touches the hull (no slack rows): some point lies on it
    assert np.all(np.min(np.abs(pts @ p[:, :3].T - p[:, 3]), axis=0) < 1e-6)


def test_bad_input_raises():
    with pytest.raises(ValueError, match="non-coplanar"):
        render.hull_planes(np.eye(3))
    with pytest.raises(ValueError, match="non-coplanar"):
        render.hull_planes(np.c_[np.random.default_rng(0).normal(size=(8, 2)), np.zeros(8)])
    with pytest.raises(ValueError, match="vertices"):
        render.hull_planes(np.zeros((8, 2)))
    cube = render.hull_planes(SIGNS * 0.02)
    with pytest.raises(ValueError, match="f = 5"):
        render.pad_planes(cube, 5)
    with pytest.raises(ValueError, match="planes"):
        render.pad_planes(cube[:, :3], 8)
    padded = render.pad_planes(cube, 8)
    assert padded.shape == (8, 4) and padded.dtype == np.float32
    np.testing.assert_array_equal(padded[6:], [[0, 0, 0, 1]] * 2)
    boxes = _no_boxes()
    planes = padded[None]
    with pytest.raises(ValueError, match="hull_planes"):
        render.render_boxes(*boxes, CAM32, planes[..., :3], np.ones(1, bool))
    with pytest.raises(ValueError, match="hull_planes"):
        render.render_boxes(*boxes, CAM32, planes[0], np.ones(1, bool))
    with pytest.raises(ValueError, match="hull_valid"):
        render.render_boxes(*boxes, CAM32, planes, np.ones(2, bool))
    with pytest.raises(ValueError, match="both or neither"):
        render.render_boxes(*boxes, CAM32, planes)
    with pytest.raises(ValueError, match="both or neither"):
        render.render_boxes(*boxes, CAM32, hull_valid=np.ones(1, bool))
    with pytest.raises(ValueError, match="planes"):
        render.place_hulls(planes[..., :3], np.zeros(3), 0.02)
    with pytest.raises(ValueError, match="pose"):
        render.place_hulls(planes, np.zeros(2), 0.02)


# ----------------------------------------------------------------------------- hull vs box

@pytest.mark.parametrize("offset,half,pose", [
    ((0.0, 0.0, 0.0), (0.06, 0.06, 0.06), (0.2, -0.2, 0.25)),
    ((0.02, -0.01, 0.01), (0.05, 0.08, 0.12), (-0.2, 0.15, -1.2)),
], ids=["cube", "off-com-cuboid"])
def test_cube_as_hull_equals_cube_as_box(offset, half, pose):
    offset, half = np.asarray(offset), np.asarray(half)
    com_h = half[2] - offset[2]  # resting on the table
    pose = jnp.asarray(pose, jnp.float32)
    bpos, bmat = render.place_boxes(jnp.asarray([offset, offset], jnp.float32), pose, com_h)
    bhalf = np.stack([half, half])
    box = _render(bpos, bmat, bhalf, np.array([True, False]))
    local = render.pad_planes(render.hull_planes(offset + SIGNS * half), 8)[None]
    planes = render.place_hulls(jnp.asarray(local), pose, com_h)
    hull = _render(bpos, bmat, bhalf, np.zeros(K, bool), planes, np.ones(1, bool))
    assert np.sum(box["geom"] == 0) > 30  # a real block, with side faces in view
    assert len(np.unique(box["rgb"][box["geom"] == 0], axis=0)) >= 3
    np.testing.assert_array_equal(hull["geom"], np.where(box["geom"] == 0, K, box["geom"]))
    np.testing.assert_allclose(hull["depth"], box["depth"], atol=1e-5, rtol=0)
    np.testing.assert_array_equal(hull["rgb"], box["rgb"])
    # the padding rows stayed (0, 0, 0, 1) through place_hulls
    np.testing.assert_array_equal(np.asarray(planes)[0, 6:], [[0, 0, 0, 1]] * 2)


def test_place_hulls_matches_numpy():
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(12, 3)) * 0.04
    local = render.hull_planes(pts)
    x, y, yaw, com_h = 0.1, -0.05, 2.0, 0.03
    world = np.asarray(render.place_hulls(jnp.asarray(local[None]),
                                          jnp.asarray([x, y, yaw], jnp.float32), com_h))[0]
    c, s = math.cos(yaw), math.sin(yaw)
    wpts = np.c_[x + c * pts[:, 0] - s * pts[:, 1], y + s * pts[:, 0] + c * pts[:, 1],
                 com_h + pts[:, 2]]
    ref = render.hull_planes(wpts)
    # the same set of planes (rows in any order)
    dist = np.abs(world[:, None, :] - ref[None, :, :]).max(-1)
    assert world.shape == ref.shape and np.all(dist.min(1) < 1e-5) and np.all(dist.min(0) < 1e-5)


# ----------------------------------------------------------------------------- vs mj_ray

def _mesh_scene():
    """Local vertices, poses and com heights of three convex meshes on the table."""
    hexa = _prism(16, 0.05, 0.08)  # a cylinder of 16 sides, 5 cm radius, 8 cm tall
    tri = _prism(3, 0.06, 0.04, phase=0.2)  # triangular prism
    rng = np.random.default_rng(5)
    blob = rng.normal(size=(10, 3)) * 0.03  # generic polytope: slanted faces, triangles
    blob -= blob.mean(0)
    return [(hexa, (0.05, -0.03, 0.3), 0.04), (tri, (-0.11, 0.09, 1.1), 0.02),
            (blob, (-0.08, -0.12, -0.7), 0.12)]


def _mesh_model(scene):
    f = lambda a: " ".join(repr(float(x)) for x in np.asarray(a).reshape(-1))
    assets, bodies = [], []
    for i, (v, (x, y, yaw), com_h) in enumerate(scene):
        assets.append(f'<mesh name="m{i}" vertex="{f(v)}"/>')
        bodies.append(f'<body pos="{x} {y} {com_h}" quat="{f(_yaw_quat(yaw))}">'
                      f'<geom name="g{i}" type="mesh" mesh="m{i}"/></body>')
    xml = f"""<mujoco>
  <asset>{''.join(assets)}</asset>
  <worldbody>
    <geom name="table" type="plane" size="0.5 0.5 0.01"/>
    {''.join(bodies)}
    <geom type="box" pos="0 0 0.4" size="0.3 0.3 0.01" group="{GRIPPER_GROUP}"/>
  </worldbody>
</mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    return m, d


def _mj_ray_image(m, d, cam):
    origin, dirs = render.camera_rays(cam)
    s = cam.image_size
    gg = np.ones(6, np.uint8)
    gg[GRIPPER_GROUP] = 0
    gid = np.zeros(1, np.int32)
    nrm = np.zeros(3)
    dist, geom, normal = np.full((s, s), np.inf), np.full((s, s), -2), np.zeros((s, s, 3))
    for i in range(s):
        for j in range(s):
            x = mujoco.mj_ray(m, d, origin.astype(np.float64), dirs[i, j].astype(np.float64),
                              gg, 1, -1, gid, nrm)
            if x >= 0:
                dist[i, j], geom[i, j], normal[i, j] = x, gid[0], nrm
    return dist, geom, normal


def test_depth_matches_mj_ray_on_convex_meshes():
    scene = _mesh_scene()
    m, d = _mesh_model(scene)
    planes = [render.hull_planes(v) for v, _, _ in scene]
    f = max(len(p) for p in planes)
    world = np.concatenate([
        np.asarray(render.place_hulls(jnp.asarray(render.pad_planes(p, f)[None]),
                                      jnp.asarray(pose, jnp.float32), com_h))
        for p, (_, pose, com_h) in zip(planes, scene, strict=True)])
    # the placement is MuJoCo's: the compiled (recentred, reoriented) mesh vertices in the world
    # frame are our vertices at our pose, and lie on our world planes' boundary
    gids = [m.geom(f"g{g}").id for g in range(len(scene))]
    for g, (v, (x, y, yaw), com_h) in enumerate(scene):
        gid = gids[g]
        a, n = m.mesh_vertadr[m.geom_dataid[gid]], m.mesh_vertnum[m.geom_dataid[gid]]
        mj_w = m.mesh_vert[a:a + n] @ d.geom_xmat[gid].reshape(3, 3).T + d.geom_xpos[gid]
        c, s = math.cos(yaw), math.sin(yaw)
        ours = np.c_[x + c * v[:, 0] - s * v[:, 1], y + s * v[:, 0] + c * v[:, 1], com_h + v[:, 2]]
        assert np.abs(mj_w[:, None] - ours[None]).max(-1).min(1).max() < 1e-6
        viol = mj_w @ world[g, :, :3].T.astype(np.float64) - world[g, :, 3]
        assert viol.max() < 1e-6

    out = _render(*_no_boxes(), world, np.ones(len(scene), bool))
    dist, geom, normal = _mj_ray_image(m, d, CAM32)
    slot_of_geom = np.full(m.ngeom, -3)  # -3: never hit (the gripper group is excluded)
    slot_of_geom[m.geom("table").id] = render.TABLE_ID
    slot_of_geom[gids] = K + np.arange(len(scene))
    slot = np.where(geom >= 0, slot_of_geom[np.maximum(geom, 0)], render.NO_HIT)
    for p in range(len(scene)):
        assert np.sum(out["geom"] == K + p) > 10, p  # each mesh is in view
    np.testing.assert_array_equal(out["geom"], slot)
    assert np.array_equal(np.isinf(out["depth"]), np.isinf(dist))
    hit = np.isfinite(dist)
    assert np.abs(out["depth"][hit] - dist[hit]).max() < DEPTH_TOL
    # colour: the shade of mj_ray's face normal; <= 1 level for float32 vs float64 rounding
    on = out["geom"] >= 0
    shade = np.array([render.face_shade(tuple(n)) for n in normal[on]])
    ref = np.round(np.clip(np.asarray(render.BLOCK_RGB) * shade[:, None], 0, 1) * 255)
    assert np.abs(out["rgb"][on].astype(int) - ref).max() <= 1


# ----------------------------------------------------------------------------- properties

def test_padding_invalid_parallel_and_ties():
    pose = jnp.asarray([0.03, 0.02, 0.4], jnp.float32)
    local = render.hull_planes(_prism(6, 0.05, 0.06))  # hexagonal prism, 8 planes
    place = lambda p: np.asarray(render.place_hulls(jnp.asarray(p[None]), pose, 0.03))
    boxes = _no_boxes()
    table = _render(*boxes)
    base = _render(*boxes, place(local), np.ones(1, bool))
    assert np.sum(base["geom"] == K) > 8
    # padded to 13 rows: identical (bitwise) to the unpadded hull
    padded = _render(*boxes, place(render.pad_planes(local, 13)), np.ones(1, bool))
    for key in base:
        np.testing.assert_array_equal(padded[key], base[key])
    # invalid: the table-only image
    off = _render(*boxes, place(local), np.zeros(1, bool))
    for key in base:
        np.testing.assert_array_equal(off[key], table[key])
    # a parallel plane (0, 0, 0, -1) that no point satisfies: the hull is empty
    empty = np.concatenate([local, [[0, 0, 0, -1]]]).astype(np.float32)
    out = _render(*boxes, place(empty), np.ones(1, bool))
    np.testing.assert_array_equal(out["geom"], table["geom"])
    # ties: the same hull twice -> hull 0 everywhere (hull 1 where hull 0 is invalid)
    two = np.concatenate([place(local), place(local)])
    out = _render(*boxes, two, np.ones(2, bool))
    np.testing.assert_array_equal(out["geom"], base["geom"])
    out = _render(*boxes, two, np.array([False, True]))
    np.testing.assert_array_equal(out["geom"], np.where(base["geom"] == K, K + 1, base["geom"]))
    # a box above the hull hides it; a hull above a box hides the box
    bpos = np.array([[0.03, 0.02, 0.1], [0.0, 0.0, 0.0]])
    bhalf = np.array([[0.03, 0.03, 0.02], [0.01, 0.01, 0.01]])
    over = _render(bpos, boxes[1], bhalf, np.array([True, False]), place(local), np.ones(1, bool))
    box_px = over["geom"] == 0
    assert box_px.sum() > 4 and np.sum(over["geom"] == K) > 4
    assert np.all(base["geom"][box_px] == K)  # the box is seen where the hull was
    np.testing.assert_array_equal(over["geom"][~box_px], base["geom"][~box_px])
    under = _render(bpos - [0, 0, 0.09], boxes[1], bhalf, np.array([True, False]), place(local),
                    np.ones(1, bool))
    np.testing.assert_array_equal(under["geom"], base["geom"])  # the box's top is in the prism


def test_vmap_and_render_observation():
    local = render.pad_planes(render.hull_planes(_prism(5, 0.06, 0.05)), 8)[None]
    poses = jnp.asarray([[0.0, 0.0, 0.1], [0.1, -0.1, 2.0]], jnp.float32)
    planes = jax.vmap(lambda p: render.place_hulls(jnp.asarray(local), p, 0.025))(poses)
    boxes = [jnp.asarray(np.stack([b, b])) for b in _no_boxes()]
    hv = jnp.ones((2, 1), bool)
    f = jax.jit(jax.vmap(lambda *a: render.render_boxes(*a[:4], CAM32, *a[4:])))
    out = f(*boxes, planes, hv)
    obs = jax.jit(jax.vmap(lambda *a: render.render_observation(*a[:4], CAM32, *a[4:])))(
        *boxes, planes, hv)
    assert obs.shape == (2, 32, 32, 4) and obs.dtype == jnp.uint8
    for i in range(2):
        one = _render(*(np.asarray(b[i]) for b in boxes), planes[i], hv[i])
        np.testing.assert_array_equal(np.asarray(out["geom"][i]), one["geom"])
        np.testing.assert_array_equal(np.asarray(out["rgb"][i]), one["rgb"])
        np.testing.assert_array_equal(np.asarray(obs[i, ..., :3]), one["rgb"])
        assert np.sum(one["geom"] == K) > 8
