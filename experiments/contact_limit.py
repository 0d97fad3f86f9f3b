"""Grasp outcomes of the same world under EnvConfig variants, at the same placements and actions.

    python experiments/contact_limit.py jax 250 50 base,mcp16

argv: physics (EnvConfig.impl), random grasps per shape class, worlds per compiled call, and
the variants (VARIANTS; the first is the reference). The grasps are bench agree's (random
grasps per class of assets/novel.json's objects, then every predefined grasp at 2
placements). Per class: each variant's success, its agreement with the reference and the
grasps only one of them lifted, and the wall-clock of each (compiles included in the first
class). Prints a row per class and writes
experiments/results/contact-limit-<backend>/ab_<impl>_<n>_<variants after the first>.json
(backend: jax.default_backend()).
Issue 36 used it to choose the cpu preset's max_contact_points (docs/results.md).
"""
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from wce_mjx import env as E  # noqa: E402
from wce_mjx.config import EnvConfig  # noqa: E402
from wce_mjx.lab.bench import agree as A  # noqa: E402

VARIANTS = {
    "base": {},
    "dt8": dict(dt=0.008),
    "dt8short": dict(dt=0.008, t_descend=0.15, t_close=0.15, t_lift=0.2, t_hold=0.1),
    "mcp32": dict(max_contact_points=32),
    "mcp24": dict(max_contact_points=24),
    "mcp16": dict(max_contact_points=16),
    "si2": dict(solver_iterations=2, ls_iterations=4),
}


def main() -> int:
    impl, n, batch, names = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4].split(",")
    envs = {k: E.GraspEnv(EnvConfig(objects=A.OBJECTS, impl=impl, **VARIANTS[k])) for k in names}
    ref = envs[names[0]]
    rows = []
    cases = [(c, A.CLASSES[c], k) for k, c in enumerate(A.CLASSES)] + [("predefined", (), -1)]
    compiled = {k: None for k in names}
    for cname, ids, k in cases:
        if cname == "predefined":
            st, act = A.predefined_grasps(ref, 2, 1000)
        else:
            st, act = A.random_grasps(ref, ids, n, k)
        res, wall = {}, {}
        for v in names:
            t = time.perf_counter()
            res[v], compiled[v] = A.simulate(envs[v], st, act, batch, compiled[v])
            wall[v] = round(time.perf_counter() - t, 1)
        row = {"class": cname, "n": int(act.shape[0])}
        for v in names:
            row[f"succ_{v}"] = round(float(np.mean(res[v]["reward"])), 4)
        for v in names[1:]:
            a, b = res[names[0]]["reward"] > 0, res[v]["reward"] > 0
            row[f"agree_{v}"] = round(float(np.mean(a == b)), 4)
            row[f"only_base_{v}"] = int(np.sum(a & ~b))
            row[f"only_{v}"] = int(np.sum(~a & b))
        row["wall"] = wall
        print(row, flush=True)
        rows.append(row)
    out = ROOT / "experiments" / "results" / f"contact-limit-{jax.default_backend()}"
    out.mkdir(parents=True, exist_ok=True)
    (out / f"ab_{impl}_{n}_{'-'.join(names[1:])}.json").write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
