"""How well any top-down grasp can do on each object at the learning check's Table I placements:
the ceiling a search could reach if its critic were perfect.

    python experiments/grasp_ceiling.py --grasps 128 --out experiments/results/grasp-ceiling-cpu

For every placement of Table I (EvalConfig's placement seed, `--episodes` per object, the
objects of `--blocks`), each object's predefined grasps (the set file's) and `--grasps` random
ones (a point of the footprint's bounding box in the block frame, a uniform yaw) are
simulated in `--physics` (default C MuJoCo: the same model, 20x faster than MJX on a CPU,
outcomes agreeing with MJX on 95.6-99.2% of random grasps, BENCHMARKS.md). A grasp whose
action lies outside [-1, 1]^3 (its point beyond the workspace) is clipped as any policy's
would be. Per object: the share of placements some grasp lifts (the ceiling), the share some
predefined grasp lifts, and a random grasp's success. Writes ceiling.md and ceiling.json.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from wce_mjx import blocks, train  # noqa: E402
from wce_mjx.config import EvalConfig  # noqa: E402
from wce_mjx.env import GraspEnv, State, batch_grasp, grasp_to_world, pose_to_action  # noqa: E402
from wce_mjx.evaluator import chunked, grasp_batch, make_episodes  # noqa: E402


def candidates(block: blocks.Block, n: int, rng: np.random.Generator) -> np.ndarray:
    """The block's predefined grasps then n random ones, (x m, y m, yaw rad) in its frame."""
    fp = np.asarray(block.footprint, float)
    lo, hi = fp.min(0), fp.max(0)
    rand = np.column_stack([rng.uniform(lo[0], hi[0], n), rng.uniform(lo[1], hi[1], n),
                            rng.uniform(-math.pi / 2, math.pi / 2, n)])
    return np.concatenate([np.asarray(block.grasps, float).reshape(-1, 3), rand])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--blocks", default="assets/novel.json")
    p.add_argument("--splits", default="train,test,novel")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--grasps", type=int, default=128, help="random grasps per placement")
    p.add_argument("--physics", default="native")
    p.add_argument("--seed", type=int, default=0, help="of the random grasps")
    p.add_argument("--out", default="experiments/results/grasp-ceiling-cpu")
    args = p.parse_args(argv)
    cfg = train.PRESETS["cpu"]().env.with_impl(args.physics)
    cfg = dataclasses.replace(cfg, objects=args.blocks)
    cfg.validate("env")
    env = GraspEnv(cfg)
    objs = blocks.load(args.blocks)
    splits = [s for s in args.splits.split(",") if s]
    chosen = [b for b in objs.blocks if b.split in splits]
    eps = make_episodes(env, EvalConfig(episodes=args.episodes), tuple(b.id for b in chosen))
    poses, ids = np.asarray(eps.states.pose), np.asarray(eps.block_ids)
    rng = np.random.default_rng(args.seed)
    rows, t0 = [], time.time()
    for b in chosen:
        idx = np.flatnonzero(ids == b.id)
        g = candidates(b, args.grasps, rng)  # [G, 3]
        n_pre = len(b.grasps)
        world = np.asarray(grasp_to_world(jnp.asarray(g)[None], jnp.asarray(poses[idx])[:, None]))
        act = np.asarray(pose_to_action(jnp.asarray(world), cfg))  # [P, G, 3]
        reach = np.all(np.abs(act) <= 1.0, axis=-1)
        act = np.clip(act, -1.0, 1.0).reshape(-1, 3)
        st = State(block_id=jnp.full((len(act),), b.id, jnp.int32),
                   pose=jnp.asarray(np.repeat(poses[idx], len(g), axis=0)))
        r = chunked(lambda s, a: batch_grasp(env, s, a)[0], len(act), grasp_batch(256), st,
                    jnp.asarray(act))
        lift = (np.asarray(r) > 0.5).reshape(len(idx), len(g))
        row = {"block": b.id, "name": b.name, "split": b.split, "placements": len(idx),
               "predefined": n_pre, "random": args.grasps,
               "ceiling": float(lift.any(1).mean()),
               "predefined_ceiling": float(lift[:, :n_pre].any(1).mean()) if n_pre else None,
               "random_success": float(lift[:, n_pre:].mean()),
               "reachable": float(reach.mean())}
        rows.append(row)
        pc = row["predefined_ceiling"]
        pre = "-" if pc is None else f"{100 * pc:5.1f}%"
        print(f"{b.split:6s} {b.name:12s} ceiling {100 * row['ceiling']:5.1f}%  predefined {pre}"
              f"  random grasp {100 * row['random_success']:5.1f}%  reachable "
              f"{100 * row['reachable']:5.1f}%  ({time.time() - t0:.0f} s)", flush=True)
    out = ROOT / args.out
    out.mkdir(parents=True, exist_ok=True)
    meta = {"command": "python experiments/grasp_ceiling.py " + " ".join(argv or sys.argv[1:]),
            "physics": args.physics, "episodes": args.episodes, "grasps": args.grasps,
            "blocks": args.blocks, "jax": jax.__version__, "wall_s": time.time() - t0}
    (out / "ceiling.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    lines = [f"# Grasp ceiling per object ({args.physics}, {args.episodes} Table I placements, "
             f"{args.grasps} random grasps + the predefined ones each)", "",
             f"`{meta['command']}`", "",
             "| split | object | ceiling | predefined grasps' | a random grasp | reachable |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        pre = "-" if r["predefined_ceiling"] is None else f"{100 * r['predefined_ceiling']:.0f}%"
        lines.append(f"| {r['split']} | {r['name']} | {100 * r['ceiling']:.0f}% | {pre} | "
                     f"{100 * r['random_success']:.1f}% | {100 * r['reachable']:.0f}% |")
    for s in splits:
        rs = [r for r in rows if r["split"] == s]
        if rs:
            lines.append(f"| {s} | mean | {100 * np.mean([r['ceiling'] for r in rs]):.1f}% | | "
                         f"{100 * np.mean([r['random_success'] for r in rs]):.1f}% | |")
    (out / "ceiling.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {out / 'ceiling.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
