"""The JAX camera (wce_mjx/render.py) against MuJoCo's C ray caster `mujoco.mj_ray`.

Every scene is built twice: as box arrays for `render_boxes` and as an MJCF (table plane + boxes
+ a stand-in gripper geom in group GRIPPER_GROUP that must stay invisible) for `mj_ray`, which
casts the same rays (`camera_rays`) with that group excluded. Small images (32 x 32) keep this
CPU-cheap; one 128 x 128 scene covers the paper's size.
"""

from __future__ import annotations

import functools
import itertools
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from wce_mjx import blocks, render
from wce_mjx.config import CameraConfig, ConfigError

K = blocks.MAX_CUBES
GRIPPER_GROUP = 3
DEPTH_TOL = 1e-4  # m, the project's requirement
CAM32 = CameraConfig(image_size=32)
CAM128 = CameraConfig()


@functools.cache
def _renderer(cam: CameraConfig):
    """One compiled per-world renderer per camera (shared by every test)."""
    return jax.jit(functools.partial(render.render_boxes, cam=cam))


def _render(cam, pos, mat, half, valid):
    out = _renderer(cam)(jnp.asarray(pos, jnp.float32), jnp.asarray(mat, jnp.float32),
                         jnp.asarray(half, jnp.float32), jnp.asarray(valid))
    return {k: np.asarray(v) for k, v in out.items()}


def _mjcf(pos, mat, half, valid) -> tuple[str, np.ndarray]:
    """MJCF of the table, the valid boxes (static geoms) and a gripper-group box that would
    occlude the scene; and slot_of_geom: int[ngeom] box slot of each geom (-1 table, -3 other)."""
    geoms, slots = [], [-1]
    for k, (p, r, h, v) in enumerate(zip(pos, mat, half, valid, strict=True)):
        if not v:
            continue
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, np.asarray(r, np.float64).reshape(-1))
        f = lambda a: " ".join(repr(float(x)) for x in a)
        geoms.append(f'<geom type="box" pos="{f(p)}" quat="{f(q)}" size="{f(h)}" '
                     f'material="m{k % 2}"/>')
        slots.append(k)
    slots.append(-3)
    xml = f"""<mujoco>
  <asset><material name="m0" rgba="0.8 0.2 0.2 1"/><material name="m1" rgba="0.2 0.8 0.2 1"/>
  </asset>
  <worldbody>
    <geom type="plane" size="0.5 0.5 0.01" rgba="0.6 0.6 0.6 1"/>
    {''.join(geoms)}
    <geom type="box" pos="0 0 0.4" size="0.3 0.3 0.01" group="{GRIPPER_GROUP}"/>
  </worldbody>
</mujoco>"""
    return xml, np.asarray(slots)


def _mj_ray_image(m, d, cam, slot_of_geom=None):
    """C reference: distance (inf = no hit), box slot (-1 table, -2 none), normal per pixel."""
    origin, dirs = render.camera_rays(cam)
    s = cam.image_size
    gg = np.ones(6, np.uint8)
    gg[GRIPPER_GROUP] = 0
    gid = np.zeros(1, np.int32)
    nrm = np.zeros(3)
    dist = np.full((s, s), np.inf)
    geom = np.full((s, s), -2)
    normal = np.zeros((s, s, 3))
    pnt = origin.astype(np.float64)
    for i in range(s):
        for j in range(s):
            x = mujoco.mj_ray(m, d, pnt, dirs[i, j].astype(np.float64), gg, 1, -1, gid, nrm)
            if x >= 0:
                dist[i, j] = x
                geom[i, j] = gid[0] if slot_of_geom is None else slot_of_geom[gid[0]]
                normal[i, j] = nrm
    return dist, geom, normal


def _expected_rgb(geom, normal):
    shade = np.array([[render.face_shade(tuple(n)) if g >= 0 else 0.0 for g, n in
                       zip(grow, nrow, strict=True)] for grow, nrow in
                      zip(geom, normal, strict=True)])
    col = np.where((geom >= 0)[..., None], np.asarray(render.BLOCK_RGB) * shade[..., None],
                   np.where((geom == -1)[..., None],
                            np.asarray(render.TABLE_RGB) * render.face_shade((0, 0, 1)),
                            np.asarray(render.BACKGROUND_RGB)))
    return np.round(np.clip(col, 0, 1) * 255).astype(int)


def _compare(cam, pos, mat, half, valid):
    """Render and cast with mj_ray; assert depth, hit geom and colour agree. Returns max error."""
    out = _render(cam, pos, mat, half, valid)
    xml, slots = _mjcf(pos, mat, half, valid)
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    dist, geom, normal = _mj_ray_image(m, d, cam, slots)
    np.testing.assert_array_equal(out["geom"], geom)
    assert np.array_equal(np.isinf(out["depth"]), np.isinf(dist))
    hit = np.isfinite(dist)
    err = np.abs(out["depth"][hit] - dist[hit]).max()
    assert err < DEPTH_TOL, err
    # colour: the shade of mj_ray's normal; <= 1 level for float32 vs float64 rounding
    assert np.abs(out["rgb"].astype(int) - _expected_rgb(geom, normal)).max() <= 1
    return float(err)


def _random_scene(rng, arbitrary: bool):
    n = int(rng.integers(1, K + 1))
    valid = np.zeros(K, bool)
    valid[rng.choice(K, n, replace=False)] = True
    half = rng.uniform(0.01, 0.08, (K, 3))
    xy = rng.uniform(-0.25, 0.25, (K, 2))
    if arbitrary:
        q = rng.normal(size=(K, 4))
        mat = np.stack([_quat_mat(qq / np.linalg.norm(qq)) for qq in q])
        z = rng.uniform(0.0, 0.2, K)
    else:
        mat = np.asarray(render.yaw_matrix(jnp.asarray(rng.uniform(-math.pi, math.pi, K))))
        z = np.where(rng.random(K) < 0.5, half[:, 2], rng.uniform(0.0, 0.2, K))  # some on the table
    pos = np.concatenate([xy, z[:, None]], 1)
    return pos, mat, half, valid


def _quat_mat(q):
    r = np.zeros(9)
    mujoco.mju_quat2Mat(r, np.asarray(q, np.float64))
    return r.reshape(3, 3)


def _block_scene(block_id: int, pose) -> tuple[np.ndarray, ...]:
    t, i = blocks.paper().tables, blocks.paper().index(block_id)
    pos, mat = render.place_boxes(jnp.asarray(t.cube_pos[i]), jnp.asarray(pose, jnp.float32),
                                  jnp.asarray(t.com_height[i]))
    return np.asarray(pos), np.asarray(mat), t.cube_half[i], t.cube_valid[i]


# ----------------------------------------------------------------------------- geometry

def test_camera_rays_shapes_and_orientation():
    origin, dirs = render.camera_rays(CAM32)
    assert origin.shape == (3,) and origin.dtype == np.float32
    assert dirs.shape == (32, 32, 3) and dirs.dtype == np.float32
    np.testing.assert_allclose(origin, [0, 0, CAM32.height])
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=-1), 1.0, atol=1e-6)
    assert np.all(dirs[..., 2] < 0)
    assert dirs[0, 16, 1] > 0 and dirs[-1, 16, 1] < 0  # row 0 = +y side
    assert dirs[16, 0, 0] < 0 and dirs[16, -1, 0] > 0  # column 0 = -x side
    # the image edge makes half the field of view with the axis; the first pixel centre lies
    # half a pixel (tan(fovy / 2) / 32 on the unit plane) inside it
    t = math.tan(math.radians(CAM32.fovy_deg) / 2)
    np.testing.assert_allclose(dirs[0, 0, 0] / -dirs[0, 0, 2], -t * (1 - 1 / 32), rtol=1e-6)
    np.testing.assert_allclose(dirs[0, 0, 1] / -dirs[0, 0, 2], t * (1 - 1 / 32), rtol=1e-6)


def test_project_inverts_the_rays():
    origin, dirs = render.camera_rays(CAM32)
    t = np.linspace(0.5, 1.0, 32 * 32).reshape(32, 32, 1)
    pts = origin + t * dirs.astype(np.float64)
    rc = render.project(pts, CAM32)
    rows, cols = np.meshgrid(np.arange(32), np.arange(32), indexing="ij")
    np.testing.assert_allclose(rc[..., 0], rows, atol=1e-4)
    np.testing.assert_allclose(rc[..., 1], cols, atol=1e-4)


def _corners(pos, mat, half, valid):
    signs = np.array(list(itertools.product((-1, 1), repeat=3)), float)  # [8, 3]
    c = pos[:, None, :] + np.einsum("kja,kca->kcj", mat, signs[None] * half[:, None, :])
    return c[valid].reshape(-1, 3)


def _in_image(rc, cam) -> bool:
    # strictly inside the span of pixel centres: the block never touches the image border
    return bool(np.all((rc >= 0) & (rc <= cam.image_size - 1)))


def _block_corners_np(block_id: int, x: float, y: float, yaws: np.ndarray) -> np.ndarray:
    """World corners float[Y, 8 n, 3] of a block's valid cubes at (x, y, yaw) for every yaw,
    computed in numpy from the paper's tables (independent of render.place_boxes)."""
    t, i = blocks.paper().tables, blocks.paper().index(block_id)
    v = t.cube_valid[i]
    signs = np.array(list(itertools.product((-1, 1), repeat=3)), float)
    local = (t.cube_pos[i][v][:, None, :] + signs[None] * t.cube_half[i][v][:, None, :])
    local = local.reshape(-1, 3).astype(np.float64)
    c, s = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
    wx = x + c * local[None, :, 0] - s * local[None, :, 1]
    wy = y + s * local[None, :, 0] + c * local[None, :, 1]
    wz = np.broadcast_to(t.com_height[i] + local[None, :, 2], wx.shape)
    return np.stack([wx, wy, wz], -1)


def test_place_boxes_matches_numpy():
    rng = np.random.default_rng(4)
    for bid in (4, 15, 18):
        pose = (*rng.uniform(-0.15, 0.15, 2), rng.uniform(-math.pi, math.pi))
        c = _corners(*_block_scene(bid, pose))
        ref = _block_corners_np(bid, pose[0], pose[1], np.array([pose[2]]))[0]
        np.testing.assert_allclose(np.sort(c, 0), np.sort(ref, 0), atol=1e-6)


def test_whole_block_in_view_anywhere_in_workspace():
    """Every corner of every block (and of a generic 30 x 5 x 10 cm box) projects inside the
    default 128 x 128 image for COM on the workspace border and corners and any yaw; a narrower
    camera fails the same check, so the check can fail."""
    h = 0.15  # EnvConfig.workspace_half
    coms = [(x, y) for x in (-h, 0.0, h) for y in (-h, 0.0, h)]
    yaws = np.linspace(-math.pi, math.pi, 145)
    narrow = CameraConfig(fovy_deg=30.0)
    narrow_fails = False
    for bid in blocks.paper().ids:
        for x, y in coms:
            c = _block_corners_np(bid, x, y, yaws)
            assert _in_image(render.project(c, CAM128), CAM128), (bid, x, y)
            narrow_fails |= not _in_image(render.project(c, narrow), narrow)
    assert narrow_fails
    # a 30 cm x 5 cm x 10 cm box, COM 5 cm up, at every workspace corner and yaw
    signs = np.array(list(itertools.product((-1, 1), repeat=3)), float)
    local = signs * np.array([0.15, 0.025, 0.05]) + np.array([0, 0, 0.05])
    for x, y in [(h, h), (-h, h), (h, -h), (-h, -h)]:
        c, s = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
        pts = np.stack([x + c * local[:, 0] - s * local[:, 1],
                        y + s * local[:, 0] + c * local[:, 1],
                        np.broadcast_to(local[:, 2], (len(yaws), 8))], -1)
        assert _in_image(render.project(pts, CAM128), CAM128)
    # and rendered: I6 at a workspace corner, diagonal: no block pixel on the image border
    out = _render(CAM128, *_block_scene(16, (h, h, math.pi / 4)))
    border = np.concatenate([out["geom"][0], out["geom"][-1], out["geom"][:, 0],
                             out["geom"][:, -1]])
    assert np.all(border == render.TABLE_ID)
    assert np.sum(out["geom"] >= 0) > 100


# ----------------------------------------------------------------------------- vs mj_ray

@pytest.mark.parametrize("arbitrary", [False, True], ids=["yaw", "any-rotation"])
def test_depth_matches_mj_ray_random_boxes(arbitrary):
    rng = np.random.default_rng(1 + int(arbitrary))
    errs = [_compare(CAM32, *_random_scene(rng, arbitrary)) for _ in range(8)]
    assert max(errs) < DEPTH_TOL


def test_depth_matches_mj_ray_128():
    rng = np.random.default_rng(7)
    _compare(CAM128, *_random_scene(rng, arbitrary=True))


def test_depth_matches_mj_ray_every_block():
    rng = np.random.default_rng(3)
    for bid in blocks.paper().ids:
        pose = (*rng.uniform(-0.15, 0.15, 2), rng.uniform(-math.pi, math.pi))
        _compare(CAM32, *_block_scene(bid, pose))


def test_env_observe_matches_mj_ray_on_the_env_model():
    """GraspEnv.boxes -> render_boxes depth equals mj_ray on the env's own native model (gripper
    hovering over the block, excluded by its geom group); env.observe is observation() of it."""
    from wce_mjx import scene
    from wce_mjx.config import EnvConfig
    from wce_mjx.env import GraspEnv

    assert scene.GRIPPER_GROUP == GRIPPER_GROUP
    env = GraspEnv(EnvConfig(camera=CAM32))
    rng = np.random.default_rng(5)
    observe = jax.jit(env.observe)
    for bid in env.objects.ids:
        pose = jnp.asarray([*rng.uniform(-0.15, 0.15, 2), rng.uniform(-math.pi, math.pi)],
                           jnp.float32)
        state = env.reset(jax.random.PRNGKey(0), bid, pose)
        out = _render(CAM32, *(np.asarray(a) for a in env.boxes(state)))
        m = env.scene.model(bid)
        d = mujoco.MjData(m)
        d.qpos[:] = np.asarray(env.initial_qpos(state, pose))  # gripper right above the block
        mujoco.mj_forward(m, d)
        dist, geom, _ = _mj_ray_image(m, d, CAM32)
        slot = np.where(geom == env.scene.layout.table, -1, np.where(geom < 0, -2, geom - 1))
        np.testing.assert_array_equal(out["geom"], slot)
        hit = np.isfinite(dist)
        assert np.abs(out["depth"][hit] - dist[hit]).max() < DEPTH_TOL
        obs = np.asarray(observe(state))
        np.testing.assert_array_equal(obs[..., :3], out["rgb"])
        ref = np.asarray(render.depth_to_uint8(jnp.asarray(dist, jnp.float32), CAM32))
        assert np.abs(obs[..., 3].astype(int) - ref).max() <= 1  # quantisation boundary only


# ----------------------------------------------------------------------------- properties

def test_shapes_dtypes_and_vmap_equals_per_item():
    rng = np.random.default_rng(11)
    scenes = [_random_scene(rng, arbitrary=i % 2 == 1) for i in range(3)]
    batch = [np.stack(a) for a in zip(*scenes, strict=True)]
    f = jax.jit(jax.vmap(functools.partial(render.render_boxes, cam=CAM32)))
    out = {k: np.asarray(v) for k, v in f(*[jnp.asarray(b) for b in batch]).items()}
    assert out["rgb"].shape == (3, 32, 32, 3) and out["rgb"].dtype == np.uint8
    assert out["depth"].shape == (3, 32, 32) and out["depth"].dtype == np.float32
    assert out["geom"].shape == (3, 32, 32) and out["geom"].dtype == np.int32
    for i, sc in enumerate(scenes):
        one = _render(CAM32, *sc)
        np.testing.assert_array_equal(out["rgb"][i], one["rgb"])
        np.testing.assert_array_equal(out["geom"][i], one["geom"])
        np.testing.assert_allclose(out["depth"][i], one["depth"], rtol=1e-6)
    obs = jax.jit(jax.vmap(functools.partial(render.render_observation, cam=CAM32)))(
        *[jnp.asarray(b) for b in batch])
    assert obs.shape == (3, 32, 32, 4) and obs.dtype == jnp.uint8


def test_invalid_boxes_are_not_drawn():
    rng = np.random.default_rng(2)
    pos, mat, half, valid = _random_scene(rng, arbitrary=False)
    valid[:] = False
    out = _render(CAM32, pos, mat, half, valid)
    assert np.all(out["geom"] == render.TABLE_ID)


def test_faces_distinguishable():
    """Four 5 cm cubes off-centre, so the camera sees their tops and all four side faces: each
    face class has one colour, the five differ pairwise, and none equals the table's."""
    a = 0.22
    pos = np.array([[a, a, 0.025], [-a, a, 0.025], [a, -a, 0.025], [-a, -a, 0.025],
                    [0, 0, 0.025], [0, 0, 0.025]])
    mat = np.broadcast_to(np.eye(3), (K, 3, 3))
    half = np.full((K, 3), 0.025)
    valid = np.array([1, 1, 1, 1, 0, 0], bool)
    out = _render(CAM128, pos, mat, half, valid)
    origin, dirs = render.camera_rays(CAM128)
    hit = origin + out["depth"][..., None] * dirs  # hit points (m)
    local = hit - pos[np.clip(out["geom"], 0, None)]
    planes = {"top": (2, 1), "+x": (0, 1), "-x": (0, -1), "+y": (1, 1), "-y": (1, -1)}
    on = {n: np.abs(local[..., a] - s * 0.025) < 1e-5 for n, (a, s) in planes.items()}
    single = (out["geom"] >= 0) & (sum(m.astype(int) for m in on.values()) == 1)  # no edges
    classes = {n: single & m for n, m in on.items()}
    colours = {}
    for name, mask in classes.items():
        assert mask.sum() >= 3, name
        c = np.unique(out["rgb"][mask], axis=0)
        assert len(c) == 1, (name, c)
        colours[name] = tuple(int(v) for v in c[0])
    table = tuple(int(v) for v in np.unique(out["rgb"][out["geom"] == -1], axis=0)[0])
    vals = [*colours.values(), table]
    assert len(set(vals)) == len(vals), colours
    for (_, c1), (_, c2) in itertools.combinations(colours.items(), 2):
        assert np.abs(np.subtract(c1, c2)).max() >= 10  # at least 10 levels apart


def test_observation_depth_mapping():
    """Table -> 0, a 5 cm cube's top -> round(255 * 0.05 / 0.15), a 10 cm stack -> 170;
    RGB channels are render_boxes' rgb."""
    pos = np.zeros((K, 3))
    pos[0] = (0.0, 0.0, 0.025)  # cube in the centre
    pos[1] = (0.2, 0.0, 0.025)  # 2-cube tower at +x
    pos[2] = (0.2, 0.0, 0.075)
    mat = np.broadcast_to(np.eye(3), (K, 3, 3))
    half = np.full((K, 3), 0.025)
    valid = np.array([1, 1, 1, 0, 0, 0], bool)
    out = _render(CAM32, pos, mat, half, valid)
    obs = np.asarray(jax.jit(functools.partial(render.observation, cam=CAM32))(
        jnp.asarray(out["rgb"]), jnp.asarray(out["depth"])))
    assert obs.shape == (32, 32, 4) and obs.dtype == np.uint8
    np.testing.assert_array_equal(obs[..., :3], out["rgb"])
    depth = obs[..., 3]
    assert np.all(depth[out["geom"] == render.TABLE_ID] == 0)
    rc = render.project(np.array([[0.0, 0.0, 0.05], [0.2, 0.0, 0.1]]), CAM32)
    (r0, c0), (r1, c1) = np.round(rc).astype(int)
    assert depth[r0, c0] == round(255 * 0.05 / CAM32.depth_range) == 85
    assert depth[r1, c1] == round(255 * 0.10 / CAM32.depth_range) == 170
    # nothing hit (inf) reads 0; heights above depth_range saturate at 255
    inf = render.depth_to_uint8(jnp.full((32, 32), jnp.inf), CAM32)
    assert np.all(np.asarray(inf) == 0)
    high = render.depth_to_uint8(jnp.full((32, 32), 0.5), CAM32)
    assert np.all(np.asarray(high) == 255)


# ----------------------------------------------------------------------------- bad input

def test_bad_input_raises_before_compiling():
    ok = (np.zeros((K, 3)), np.broadcast_to(np.eye(3), (K, 3, 3)), np.ones((K, 3)),
          np.ones(K, bool))
    with pytest.raises(ValueError, match="box_mat"):
        render.render_boxes(ok[0], np.zeros((K, 3)), ok[2], ok[3], CAM32)
    with pytest.raises(ValueError, match="box_valid"):
        render.render_boxes(ok[0], ok[1], ok[2], np.ones(K - 1, bool), CAM32)
    with pytest.raises(ValueError, match="box_pos"):
        render.render_boxes(np.zeros((K, 2)), *ok[1:], CAM32)
    with pytest.raises(ValueError, match="cam"):
        render.render_boxes(*ok, cam="128")
    with pytest.raises(ConfigError, match="cam.image_size"):
        render.camera_rays(CameraConfig(image_size=4))
    with pytest.raises(ValueError, match="rgb"):
        render.observation(np.zeros((32, 32, 4), np.uint8), np.zeros((32, 32)), CAM32)
    with pytest.raises(ValueError, match="depth_m"):
        render.observation(np.zeros((32, 32, 3), np.uint8), np.zeros((16, 16)), CAM32)
