"""Camera throughput: 128 x 128 RGB-D frames/s of the JAX ray caster vs MuJoCo's C ray casts.

Implementations, all on the same scene (block I3x2: 6 cubes, 10 cm tall, at pose
(0.04, -0.03, 0.5) on the table, plus an excluded gripper-group geom above it):
  jax_render      `render.render_observation` under jit(vmap) over `batch` worlds -> uint8
                  [batch, S, S, 4] (RGB + depth). compile_s = lower + compile.
  mj_multiRay     C `mujoco.mj_multiRay` from the camera origin along the S*S pixel rays,
                  one call per frame, frames spread over a thread pool (os.cpu_count()
                  threads, one MjData each; the bindings release the GIL). Distances, geom
                  ids and normals (what an RGB-D frame needs) into per-thread buffers that are
                  reused across frames; no shading or uint8 conversion, so it does less work.
  mjx_ray         `mjx.ray` vmapped over the pixel rays and the worlds (depth + geom id only),
                  for reference (MJX's own ray casts: the alternative to this renderer).
Steady state: one warm-up call, then the median of `reps` timed calls (block_until_ready).
"""

from __future__ import annotations

import os
import statistics
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from wce_mjx import blocks, render
from wce_mjx.config import CameraConfig
from wce_mjx.lab.bench.report import DEFAULT_OUT, record

GRIPPER_GROUP = 3  # geom group of the stand-in gripper geom, excluded from every ray cast
SCENE_BLOCK = 18  # I3x2
SCENE_POSE = (0.04, -0.03, 0.5)


def scene_boxes() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The benchmark scene's boxes: pos f32[6, 3], mat f32[6, 3, 3], half f32[6, 3], valid."""
    objects = blocks.paper()
    t, i = objects.tables, objects.index(SCENE_BLOCK)
    pos, mat = render.place_boxes(t.cube_pos[i], np.asarray(SCENE_POSE, np.float32),
                                  t.com_height[i])
    return np.asarray(pos), np.asarray(mat), t.cube_half[i].copy(), t.cube_valid[i].copy()


def scene_mjcf(pos: np.ndarray, mat: np.ndarray, half: np.ndarray, valid: np.ndarray) -> str:
    """MJCF of the table plane (0.5 m half size), the valid boxes as static geoms and a
    stand-in gripper box in GRIPPER_GROUP hovering above them."""
    geoms = []
    for p, r, h, v in zip(pos, mat, half, valid, strict=True):
        if not v:
            continue
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, np.asarray(r, np.float64).reshape(-1))
        f = lambda a: " ".join(repr(float(x)) for x in a)
        geoms.append(f'<geom type="box" pos="{f(p)}" quat="{f(q)}" size="{f(h)}" '
                     'material="block"/>')
    body = "\n    ".join(geoms)
    return f"""<mujoco model="camera_bench">
  <asset><material name="block" rgba="0.85 0.25 0.2 1"/></asset>
  <worldbody>
    <geom name="table" type="plane" size="{render.TABLE_HALF} {render.TABLE_HALF} 0.01"
          material="block"/>
    {body}
    <geom name="gripper" type="box" pos="0 0 0.3" size="0.05 0.06 0.02" group="{GRIPPER_GROUP}"/>
  </worldbody>
</mujoco>"""


def geomgroup_without_gripper() -> np.ndarray:
    g = np.ones(6, np.uint8)
    g[GRIPPER_GROUP] = 0
    return g


def _time(fn, reps: int) -> float:
    fn()  # warm-up
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def bench_jax(batch: int, cam: CameraConfig, reps: int) -> dict[str, Any]:
    pos, mat, half, valid = scene_boxes()
    tile = lambda a: jnp.asarray(np.broadcast_to(a, (batch, *a.shape)).copy())
    args = tuple(tile(a) for a in (pos, mat, half, valid))
    f = jax.jit(jax.vmap(lambda p, m, h, v: render.render_observation(p, m, h, v, cam)))
    t0 = time.perf_counter()
    compiled = f.lower(*args).compile()
    compile_s = time.perf_counter() - t0
    dt = _time(lambda: compiled(*args).block_until_ready(), reps)
    return {"impl": "jax_render", "batch": batch, "frames_per_s": batch / dt,
            "compile_s": compile_s, "image_size": cam.image_size, "output": "uint8 RGB-D",
            "threads": 0}


def bench_multiray(batch: int, cam: CameraConfig, reps: int) -> dict[str, Any]:
    m = mujoco.MjModel.from_xml_string(scene_mjcf(*scene_boxes()))
    origin, dirs = render.camera_rays(cam)
    pnt = origin.astype(np.float64)
    vec = dirs.reshape(-1).astype(np.float64)
    n = cam.image_size ** 2
    gg = geomgroup_without_gripper()
    threads = max(1, min(os.cpu_count() or 1, batch))
    counts = [batch // threads + (i < batch % threads) for i in range(threads)]
    states = []
    for _ in range(threads):
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        states.append((d, np.zeros(n, np.int32), np.zeros(n), np.zeros(3 * n)))

    def work(i: int) -> None:
        d, gid, dist, normal = states[i]
        for _ in range(counts[i]):
            mujoco.mj_multiRay(m, d, pnt, vec, gg, 1, -1, gid, dist, normal, n, mujoco.mjMAXVAL)

    with ThreadPoolExecutor(threads) as pool:
        dt = _time(lambda: list(pool.map(work, range(threads))), reps)
    return {"impl": "mj_multiRay", "batch": batch, "frames_per_s": batch / dt, "compile_s": 0.0,
            "image_size": cam.image_size, "output": "f64 dist + geom + normal",
            "threads": threads}


def bench_mjx_ray(batch: int, cam: CameraConfig, reps: int) -> dict[str, Any]:
    from mujoco import mjx

    m = mujoco.MjModel.from_xml_string(scene_mjcf(*scene_boxes()))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)  # a static scene (no DoFs): geom poses come from the C data
    mx, dx = mjx.put_model(m), mjx.put_data(m, d)
    origin, dirs = render.camera_rays(cam)
    pnt = jnp.asarray(origin)
    vec = jnp.asarray(dirs.reshape(-1, 3))
    gg = tuple(int(v) for v in geomgroup_without_gripper())
    db = jax.tree.map(lambda x: jnp.broadcast_to(x, (batch, *x.shape)).copy(), dx)

    def one(d):
        dist, gid = jax.vmap(lambda v: mjx.ray(mx, d, pnt, v, gg, True, -1))(vec)
        return dist.reshape(cam.image_size, cam.image_size), gid

    f = jax.jit(jax.vmap(one))
    t0 = time.perf_counter()
    compiled = f.lower(db).compile()
    compile_s = time.perf_counter() - t0
    dt = _time(lambda: jax.block_until_ready(compiled(db)), reps)
    return {"impl": "mjx_ray", "batch": batch, "frames_per_s": batch / dt,
            "compile_s": compile_s, "image_size": cam.image_size, "output": "f32 dist + geom",
            "threads": 0}


def run(quick: bool, out: Path = DEFAULT_OUT) -> list[dict[str, Any]]:
    """Measure, print and record the rows (impl, batch, frames_per_s, compile_s, image_size)."""
    cam = CameraConfig()  # 128 x 128, the paper's size
    if quick:
        plan = [("jax", (1, 16), 3), ("multiray", (1, 16), 3), ("mjx", (1,), 2)]
    else:
        plan = [("jax", (1, 64, 256, 1024, 4096, 16384), 20),
                ("multiray", (1, 64, 1024, 4096), 3),
                ("mjx", (1, 64, 256), 10)]
    fns = {"jax": bench_jax, "multiray": bench_multiray, "mjx": bench_mjx_ray}
    rows = []
    for impl, batches, reps in plan:
        for b in batches:
            row = fns[impl](b, cam, reps)
            print(f"camera {row['impl']:12s} batch {b:6d}: {row['frames_per_s']:12,.0f} frames/s"
                  f"  (compile {row['compile_s']:.2f} s)", flush=True)
            rows.append(row)
            record("camera", rows, out)  # keep what is measured if the machine goes away
    return rows
