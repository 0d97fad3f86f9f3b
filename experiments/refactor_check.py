"""Does a refactor of the world keep its behaviour? Record, then compare.

`record` writes, for the world's object sets, (1) a digest of every field of every object's
compiled MjModel (`GraspEnv.scene.models`, in id order; float fields also as float32,
what MJX and MuJoCo Warp simulate) and (2) the outcomes of a fixed sample of random grasps per
object class through `batch_grasp` under impl="jax": every `info` field bit for bit.
`native` adds (3): the same grasps in C MuJoCo (`mj_step` in float64 on each object's own
model), reward and lift. `compare` reads two records and says which fields and grasps differ.

Object sets: the catalog (assets/blocks.json), the catalog with other options and a stronger
grip (CUSTOM: dt, solver iterations, MJX's max_contact_points, grip force), the novel set
(assets/novel.json: 6 polycubes and 2 meshes beside the catalog) and a set of meshes only
(tests/data/meshes/set.json: the two convex meshes and a non-convex L that CoACD splits in 2).
Classes (CLASSES): the catalog's polycubes, the novel polycubes, the novel set's meshes and the
mesh set's meshes; per class GRASPS random grasps (an object of the class uniform, its COM
uniform in 80% of the workspace and its yaw uniform, the grasp point uniform in the disc of
60% of the object's reach around its COM, the grasp yaw uniform: `lab.bench.agree`'s
random_grasps), BATCH worlds a call.

    python experiments/refactor_check.py record --out DIR [--grasps 1000]
    python experiments/refactor_check.py native --out DIR [--grasps 1000]
    python experiments/refactor_check.py compare DIR_BEFORE DIR_AFTER
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

import jax
import mujoco
import numpy as np

from wce_mjx import env as E
from wce_mjx.config import EnvConfig
from wce_mjx.lab.bench import agree

ROOT = Path(__file__).resolve().parents[1]
MESHES = "tests/data/meshes/set.json"
CUSTOM = EnvConfig(max_contact_points=12, dt=0.002, solver_iterations=6, ls_iterations=8,
                   grip_force=20.0)
SETS: dict[str, EnvConfig] = {
    "catalog": EnvConfig(), "custom": CUSTOM, "novel": EnvConfig(objects="assets/novel.json"),
    "meshes": EnvConfig(objects=MESHES)}
CLASSES: dict[str, tuple[str, tuple[int, ...]]] = {  # class -> (set, object ids)
    "catalog-polycubes": ("catalog", tuple(range(1, 19))),
    "novel-polycubes": ("novel", (19, 20, 21, 22, 23, 24)),
    "novel-meshes": ("novel", (25, 26)),
    "mesh-set": ("meshes", (1, 2, 3))}
GRASPS = 1000
BATCH = 250  # worlds per batch_grasp call (one compiled program per set)


def _leaves(m: mujoco.MjModel) -> dict[str, np.ndarray]:
    """Every array and size of the model, and of its option and statistic structs."""
    out = {}
    for prefix, obj in (("", m), ("opt.", m.opt), ("stat.", m.stat)):
        for name in dir(obj):
            if name.startswith("_"):
                continue
            v = getattr(obj, name)
            if isinstance(v, np.ndarray) or (isinstance(v, int | float)
                                             and not isinstance(v, bool)):
                out[prefix + name] = np.ascontiguousarray(v)
    return out


def model_digests(cfg: EnvConfig) -> dict[str, dict[str, str]]:
    """field -> {"f64": sha256 (16 hex digits) of the field over the set's objects (id
    order), "f32": the same of its float32 cast (float fields only)}."""
    env = E.GraspEnv(cfg)
    if hasattr(env, "scene"):
        models = env.scene.models
    else:  # the world before issue 35's refactor (231fb97)
        models = [env.mj_model_for_block(b) for b in env.objects.ids]
    per = [_leaves(m) for m in models]
    out = {}
    for name in sorted(per[0]):
        h64, h32 = hashlib.sha256(), hashlib.sha256()
        floating = np.issubdtype(per[0][name].dtype, np.floating)
        for leaves in per:
            v = leaves[name]
            h64.update(repr((v.dtype.str, v.shape)).encode() + v.tobytes())
            if floating:
                h32.update(v.astype(np.float32).tobytes())
        out[name] = {"f64": h64.hexdigest()[:16]} | (
            {"f32": h32.hexdigest()[:16]} if floating else {})
    return out


def record(out: Path, grasps: int) -> None:
    out.mkdir(parents=True, exist_ok=True)
    commit = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=ROOT,
                            capture_output=True, text=True).stdout.strip()
    meta = {"commit": commit, "machine": platform.processor() or platform.machine(),
            "jax": jax.__version__, "mujoco": mujoco.__version__, "grasps": grasps}
    t = time.perf_counter()
    models = {name: model_digests(cfg) for name, cfg in SETS.items()}
    meta["models_s"] = round(time.perf_counter() - t, 1)
    (out / "models.json").write_text(json.dumps(models, indent=1, sort_keys=True) + "\n")
    arrays: dict[str, np.ndarray] = {}
    summary = {}
    for k, (cls, (set_name, ids)) in enumerate(CLASSES.items()):
        env = E.GraspEnv(SETS[set_name])
        states, actions = agree.random_grasps(env, ids, grasps, seed=k)
        t = time.perf_counter()
        outs = []
        for lo in range(0, grasps, BATCH):
            chunk = jax.tree_util.tree_map(lambda x, lo=lo: x[lo:lo + BATCH], (states, actions))
            outs.append(jax.device_get(E.batch_grasp(env, *chunk)))
            print(f"  {cls}: {min(lo + BATCH, grasps)}/{grasps}", flush=True)
        reward, info = jax.tree_util.tree_map(lambda *x: np.concatenate(x), *outs)
        wall = time.perf_counter() - t
        arrays[f"{cls}/block_id"] = np.asarray(states.block_id)
        arrays[f"{cls}/pose"] = np.asarray(states.pose)
        arrays[f"{cls}/action"] = np.asarray(actions)
        arrays[f"{cls}/reward"] = np.asarray(reward)
        for key, v in info.items():
            arrays[f"{cls}/info.{key}"] = np.asarray(v)
        summary[cls] = {"set": set_name, "objects": list(ids), "grasps": grasps,
                        "success": float(np.mean(reward)), "nan": int(np.sum(info["nan"])),
                        "wall_s": round(wall, 1)}
        print(f"{cls}: {summary[cls]}", flush=True)
    np.savez_compressed(out / "grasps.npz", **arrays)
    (out / "grasps.json").write_text(json.dumps({"meta": meta, "classes": summary}, indent=1)
                                     + "\n")


def read_by_the_world() -> set[str]:
    """The model fields the world's physics reads: those mjx.Model carries, the options and
    the statistics but stat.center (the viewer's centre of the model)."""
    with contextlib.redirect_stdout(io.StringIO()):
        from mujoco import mjx
    env = E.GraspEnv(EnvConfig())
    m = env.scene.models[0] if hasattr(env, "scene") else env.mj_model_for_block(1)
    mx = mjx.put_model(m, impl="jax")
    return {k for k in _leaves(m) if k.startswith("opt.") or hasattr(mx, k) or (
        k.startswith("stat.") and k != "stat.center")}


def native(out: Path, grasps: int) -> None:
    """C MuJoCo's reward and lift of the first `grasps` grasps of every class (native.npz)."""
    try:
        from wce_mjx.lab.native import grasp
    except ImportError:  # the world before issue 35's refactor (231fb97)
        def grasp(env, state, action):
            return env.grasp_native(state, action)
    arrays = {}
    for k, (cls, (set_name, ids)) in enumerate(CLASSES.items()):
        env = E.GraspEnv(SETS[set_name])
        states, actions = agree.random_grasps(env, ids, GRASPS, seed=k)
        res = [grasp(env, E.State(block_id=states.block_id[i], pose=states.pose[i]),
                     np.asarray(actions[i])) for i in range(grasps)]
        arrays[f"{cls}/reward"] = np.array([r for r, _ in res], np.float32)
        arrays[f"{cls}/lift"] = np.array([i["lift"] for _, i in res], np.float64)
        print(f"{cls}: native success {arrays[f'{cls}/reward'].mean():.3f}", flush=True)
    out.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out / "native.npz", **arrays)


def compare(a: Path, b: Path) -> int:
    """Print the differences of two records; 0 if every field the world reads (float fields as
    float32) and every grasp output are identical."""
    ma, mb = (json.loads((p / "models.json").read_text()) for p in (a, b))
    read = read_by_the_world()
    bad = 0
    for s in sorted(set(ma) | set(mb)):
        fa, fb = ma.get(s, {}), mb.get(s, {})
        only = sorted(set(fa) ^ set(fb))
        d64 = sorted(f for f in set(fa) & set(fb) if fa[f]["f64"] != fb[f]["f64"])
        d32 = sorted(f for f in set(fa) & set(fb) if fa[f].get("f32") != fb[f].get("f32"))
        exact = [f for f in d64 if "f32" not in fa[f]]  # integer fields: no float32 digest
        worse = sorted({f for f in d32 + exact if f in read} | set(only))
        print(f"models {s}: {len(set(fa) & set(fb))} fields, {len(read & set(fa))} read by the "
              f"world; only in one record: {only or 'none'}; float64 differs: {d64 or 'none'}; "
              f"float32 or exact differs: {sorted(set(d32 + exact)) or 'none'}, of them read "
              f"by the world: {worse or 'none'}")
        bad += len(worse)
    ga, gb = (np.load(p / "grasps.npz") for p in (a, b))
    classes = sorted({k.split("/")[0] for k in ga.files})
    for cls in classes:
        keys = sorted(k for k in ga.files if k.startswith(cls + "/"))
        diff = [k.split("/")[1] for k in keys
                if k not in gb.files or not np.array_equal(ga[k], gb[k], equal_nan=True)]
        n = len(ga[f"{cls}/reward"])
        same_r = int(np.sum(ga[f"{cls}/reward"] == gb[f"{cls}/reward"])) if (
            f"{cls}/reward" in gb.files) else 0
        print(f"grasps {cls}: {n} grasps, identical rewards {same_r}/{n}; "
              f"fields not bit-identical: {diff or 'none'}")
        bad += len(diff)
    if (a / "native.npz").exists() and (b / "native.npz").exists():
        na, nb = np.load(a / "native.npz"), np.load(b / "native.npz")
        for cls in sorted({k.split("/")[0] for k in na.files}):
            ra, rb = na[f"{cls}/reward"], nb[f"{cls}/reward"]
            dl = np.abs(na[f"{cls}/lift"] - nb[f"{cls}/lift"])
            print(f"native {cls} (C MuJoCo, float64; not part of the verdict): {len(ra)} "
                  f"grasps, identical rewards {int(np.sum(ra == rb))}/{len(ra)}, lift "
                  f"identical {int(np.sum(dl == 0))}/{len(ra)}, max |lift difference| "
                  f"{dl.max():.2e} m")
    print("IDENTICAL" if bad == 0 else f"DIFFERENT ({bad} fields)")
    return 0 if bad == 0 else 1


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record")
    r.add_argument("--out", required=True)
    r.add_argument("--grasps", type=int, default=GRASPS)
    n = sub.add_parser("native")
    n.add_argument("--out", required=True)
    n.add_argument("--grasps", type=int, default=GRASPS)
    c = sub.add_parser("compare")
    c.add_argument("before")
    c.add_argument("after")
    a = p.parse_args(argv)
    if a.cmd == "record":
        record(Path(a.out), a.grasps)
        return 0
    if a.cmd == "native":
        native(Path(a.out), a.grasps)
        return 0
    return compare(Path(a.before), Path(a.after))


if __name__ == "__main__":
    sys.exit(main())
