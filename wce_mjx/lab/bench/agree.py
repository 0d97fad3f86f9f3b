"""The same physics on every implementation: grasp outcomes of the world's `impl`s ("warp":
MuJoCo Warp, "jax": MJX-JAX, "native": C MuJoCo behind the world's host callback), each
through the jitted world (jit(vmap(env.grasp)) of `--batch` worlds), against plain C MuJoCo
("mujoco": `lab.native.grasp`, an `mj_step` loop on each object's own MjModel) at the same
placements and the same open-loop controls.

Objects: the catalog and its novel companion (assets/novel.json: 26 objects, 2 of them
meshes), in classes by shape (CLASSES). Per class, `grasps` random grasps: an object of the
class uniform, its COM uniform in 80% of the workspace and its yaw uniform, the grasp point
uniform in the disc of radius REACH x the object's reach (its farthest footprint point from
the COM) around its COM and the grasp yaw uniform, so that most grasps touch the object and
a part of them lift it. Then every
predefined grasp of every object at PLACEMENTS random placements (each should lift).

Rows: class (or "predefined"), objects, grasps, success_<impl> (fraction of grasps that
lifted), agree_<a>_<b> (fraction of grasps with the same outcome), lift_mae_<a>_<b> and
lift_max_<a>_<b> (m, mean and largest absolute difference of the final lift), nan_<impl>
(grasps the world scored as blown up or dropped), overflow (MuJoCo Warp worlds whose contact
budget overflowed; they score 0), max_rows_per_world (the most constraint rows one world
needed in one step: 4 per contact) and max_pool_per_world (the most contacts of a call in
one step, over its worlds), wall_s per implementation. (Before impl "native" existed, the
plain C MuJoCo columns were named "native": experiments/results/agree-cpu/.)

    python -m wce_mjx.lab.bench agree            # 1,000 grasps per class (meant for a GPU)
    python -m wce_mjx.lab.bench.agree --grasps 200 --out experiments/results/agree-cpu
    python -m wce_mjx.lab.bench.agree --impls native,jax --batch 512 --out ...  # on a CPU
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from wce_mjx import cli
from wce_mjx import env as E
from wce_mjx.config import EnvConfig
from wce_mjx.lab import native as nat
from wce_mjx.lab.bench.report import DEFAULT_OUT, record

OBJECTS = "assets/novel.json"
# shape classes of the catalog + novel objects (ids): one cube; straight bars; L and T shapes
# one cube tall; the other flat polycubes one cube tall (S, X, U and the pentominoes N, W, Y,
# Z, F); shapes two cubes tall (tower, step, standing T and L, the 3x2 plate on its edge); meshes
CLASSES: dict[str, tuple[int, ...]] = {
    "cube": (1,), "bar": (2, 3, 5, 10, 16), "L": (4, 6, 11), "T": (7, 12),
    "plate": (8, 13, 14, 19, 20, 21, 22, 23), "standing": (9, 15, 17, 18, 24),
    "mesh": (25, 26)}
PLACEMENTS = 2  # random placements of every predefined grasp
GRASPS = 1000  # random grasps per class (full size)
REACH = 0.6  # random grasp points lie within this fraction of the object's reach


def random_grasps(env: E.GraspEnv, ids: tuple[int, ...], n: int, seed: int
                  ) -> tuple[E.State, jax.Array]:
    """n random grasps of objects `ids` (module docstring): states and actions."""
    rng = np.random.default_rng(seed)
    h = 0.8 * env.config.workspace_half
    bid = rng.choice(np.asarray(ids, np.int32), n)
    pose = np.stack([rng.uniform(-h, h, n), rng.uniform(-h, h, n),
                     rng.uniform(-math.pi, math.pi, n)], 1).astype(np.float32)
    reach = REACH * np.array([float(np.hypot(*env.objects.block(int(b)).footprint.T).max())
                              for b in bid])
    r, phi = reach * np.sqrt(rng.uniform(0, 1, n)), rng.uniform(-math.pi, math.pi, n)
    grasp = np.stack([r * np.cos(phi), r * np.sin(phi),
                      rng.uniform(-math.pi / 2, math.pi / 2, n)], 1).astype(np.float32)
    return _batch(env, bid, pose, grasp)


def predefined_grasps(env: E.GraspEnv, placements: int, seed: int
                      ) -> tuple[E.State, jax.Array]:
    """Every predefined grasp of the set at `placements` random placements each."""
    rng = np.random.default_rng(seed)
    ids, gs = env.objects.all_grasps()
    ids, gs = np.repeat(ids, placements), np.repeat(gs, placements, axis=0)
    n, h = len(ids), 0.8 * env.config.workspace_half
    pose = np.stack([rng.uniform(-h, h, n), rng.uniform(-h, h, n),
                     rng.uniform(-math.pi, math.pi, n)], 1).astype(np.float32)
    return _batch(env, ids, pose, gs)


def _batch(env, bid, pose, grasp):
    states = E.State(block_id=jnp.asarray(bid, jnp.int32), pose=jnp.asarray(pose))
    actions = E.pose_to_action(E.grasp_to_world(jnp.asarray(grasp), jnp.asarray(pose)),
                               env.config)
    return states, actions


def simulate(env: E.GraspEnv, states: E.State, actions: jax.Array, batch: int,
             compiled: Any = None) -> tuple[dict[str, np.ndarray], Any]:
    """reward, lift, nan (and overflow under impl="warp") of every grasp, through one
    compiled jit(vmap(env.grasp)) of `batch` worlds (the last chunk padded with its first
    grasp)."""
    n = int(actions.shape[0])
    out: dict[str, list[np.ndarray]] = {"reward": [], "lift": [], "nan": [], "overflow": [],
                                        "nefc": [], "pool": []}
    for lo in range(0, n, batch):
        idx = np.arange(lo, lo + batch)
        idx = np.where(idx < n, idx, lo)
        st = jax.tree_util.tree_map(lambda x, idx=idx: x[idx], states)
        act = actions[idx]
        if compiled is None:
            compiled = jax.jit(jax.vmap(env.grasp)).lower(st, act).compile()
        reward, info = jax.block_until_ready(compiled(st, act))
        keep = min(batch, n - lo)
        out["reward"].append(np.asarray(reward)[:keep])
        out["lift"].append(np.asarray(info["lift"])[:keep])
        out["nan"].append(np.asarray(info["nan"])[:keep])
        out["overflow"].append(np.asarray(info.get("overflow", np.zeros(batch, bool)))[:keep])
        out["nefc"].append(np.asarray(info.get("nefc", np.zeros(batch, int)))[:keep])
        out["pool"].append(np.asarray(info.get("nacon", np.zeros(batch, int)))[:keep] / batch)
    return {k: np.concatenate(v) for k, v in out.items()}, compiled


def native(env: E.GraspEnv, states: E.State, actions: jax.Array) -> dict[str, np.ndarray]:
    """reward, lift and nan of every grasp in plain C MuJoCo (`lab.native.grasp`)."""
    res = [nat.grasp(env, E.State(block_id=states.block_id[k], pose=states.pose[k]),
                     np.asarray(actions[k])) for k in range(int(actions.shape[0]))]
    return {"reward": np.array([r for r, _ in res], np.float32),
            "lift": np.array([i["lift"] for _, i in res], np.float32),
            "nan": np.array([i["nan"] for _, i in res], bool)}


def compare(name: str, objects: tuple[int, ...], res: dict[str, dict[str, np.ndarray]],
            wall: dict[str, float]) -> dict[str, Any]:
    """One row: success per implementation, pairwise agreement and lift difference."""
    impls = list(res)
    row: dict[str, Any] = {"class": name, "objects": ",".join(map(str, objects)),
                           "grasps": int(len(res[impls[0]]["reward"]))}
    for k in impls:
        row[f"success_{k}"] = float(np.mean(res[k]["reward"]))
    for i, a in enumerate(impls):
        for b in impls[i + 1:]:
            row[f"agree_{a}_{b}"] = float(np.mean(res[a]["reward"] == res[b]["reward"]))
            dlift = np.abs(res[a]["lift"] - res[b]["lift"])
            row[f"lift_mae_{a}_{b}"] = float(np.mean(dlift))
            row[f"lift_max_{a}_{b}"] = float(np.max(dlift))
    for k in impls:
        row[f"nan_{k}"] = int(np.sum(res[k]["nan"]))
    if "warp" in res:
        row["overflow"] = int(np.sum(res["warp"]["overflow"]))
        row["max_rows_per_world"] = int(np.max(res["warp"]["nefc"]))
        row["max_pool_per_world"] = float(np.max(res["warp"]["pool"]))
    row["wall_s"] = {k: round(v, 1) for k, v in wall.items()}
    return row


def measure(grasps: int, impls: tuple[str, ...] = ("warp", "jax"), batch: int = 64,
            seed: int = 0, out: Path = DEFAULT_OUT, classes: tuple[str, ...] = tuple(CLASSES),
            placements: int = PLACEMENTS) -> list[dict[str, Any]]:
    """Rows per class and for the predefined grasps, recorded to `<out>/agree.json` as each
    is done. impls: the world's implementations (EnvConfig.impl) beside plain C MuJoCo."""
    envs = {k: E.GraspEnv(EnvConfig(objects=OBJECTS, impl=k)) for k in impls}
    ref = envs[impls[0]]
    compiled: dict[str, Any] = {k: None for k in impls}
    rows: list[dict[str, Any]] = []
    cases = [(c, CLASSES[c], k) for k, c in enumerate(classes)] + [("predefined", (), -1)]
    for name, ids, k in cases:
        if name == "predefined":
            states, actions = predefined_grasps(ref, placements, seed + 1000)
            ids = tuple(sorted(set(np.asarray(states.block_id).tolist())))
        else:
            states, actions = random_grasps(ref, ids, grasps, seed + k)
        res, wall = {}, {}
        t = time.perf_counter()
        res["mujoco"] = native(ref, states, actions)
        wall["mujoco"] = time.perf_counter() - t
        for impl in impls:
            t = time.perf_counter()
            res[impl], compiled[impl] = simulate(envs[impl], states, actions, batch,
                                                 compiled[impl])
            wall[impl] = time.perf_counter() - t
        rows.append(compare(name, ids, res, wall))
        r = rows[-1]
        print(f"{name}: {r['grasps']} grasps, " + ", ".join(
            f"{key} {v:.4f}" for key, v in r.items()
            if key.startswith(("success_", "agree_"))) + ", " + ", ".join(
            f"{key} {v:.2e}" for key, v in r.items() if key.startswith("lift_max_"))
            + f", wall {r['wall_s']}", flush=True)
        record("agree", rows, out)
    return rows


def run(quick: bool, out: Path = DEFAULT_OUT, impls: tuple[str, ...] = ("warp", "jax")
        ) -> list[dict[str, Any]]:
    """`python -m wce_mjx.lab.bench agree [--impls warp,jax]`: GRASPS per class (quick: 8)."""
    return measure(8 if quick else GRASPS, impls, batch=8 if quick else 1024, out=out,
                   placements=1 if quick else PLACEMENTS)


def main(argv: list[str] | None = None) -> int:
    cmd = cli.Command(prog="python -m wce_mjx.lab.bench.agree", description=__doc__,
                      formatter_class=argparse.RawDescriptionHelpFormatter)
    p = cmd.parser
    p.add_argument("--grasps", type=int, default=GRASPS, help="random grasps per class")
    p.add_argument("--impls", default="warp,jax",
                   help="the world's implementations (EnvConfig.impl: warp, jax, native) "
                        "beside plain C MuJoCo")
    p.add_argument("--batch", type=int, default=64, help="worlds per compiled call")
    p.add_argument("--placements", type=int, default=PLACEMENTS,
                   help="placements of every predefined grasp")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=str(DEFAULT_OUT))
    def body(a: argparse.Namespace) -> int:
        impls = tuple(x for x in a.impls.split(",") if x)
        for k in impls:
            EnvConfig(objects=OBJECTS, impl=k).validate()  # a missing extra, before compiling
        measure(a.grasps, impls, a.batch, a.seed, Path(a.out), placements=a.placements)
        return 0

    return cmd.run(body, argv)


if __name__ == "__main__":
    sys.exit(main())
