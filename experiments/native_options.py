"""Does a C MuJoCo solver option close the gap between impl "native" and MJX-JAX's lifts?

C MuJoCo lifts 1-3 points less often than MJX-JAX on the same random grasps in every shape
class (experiments/results/agree-native-cpu/), and the CPU learning check trained in C
MuJoCo ends lower (docs/results.md, "C MuJoCo as the CPU learning check's physics"). This
re-simulates agree's 1,000 random grasps per class (the same seeds) in impl "native" with
one model option changed at a time (set on the scene's MjModels in place, so the compiled
world is reused), and prints each class's success beside MJX-JAX's recorded one.

    python experiments/native_options.py --out experiments/results/native-options-cpu
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from wce_mjx import env as E
from wce_mjx.config import EnvConfig
from wce_mjx.lab.bench import agree as A

RECORD = Path("experiments/results/agree-native-cpu/agree.json")
# (label, MjOption field -> value); "as built" changes nothing
SETTINGS = [("as built", {}), ("iterations 16", {"iterations": 16}),
            ("iterations 50, ls 20", {"iterations": 50, "ls_iterations": 20}),
            ("tolerance 0", {"tolerance": 0.0}), ("noslip 3", {"noslip_iterations": 3}),
            ("impratio 2", {"impratio": 2.0}), ("impratio 5", {"impratio": 5.0}),
            ("elliptic cone", {"cone": 1})]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--grasps", type=int, default=1000, help="random grasps per class")
    p.add_argument("--out", default="experiments/results/native-options-cpu")
    args = p.parse_args(argv)
    rec = {r["class"]: r for r in json.loads(RECORD.read_text())["rows"]}
    env = E.GraspEnv(EnvConfig(objects=A.OBJECTS, impl="native"))
    opts = [m.opt for m in env.scene.models]
    names = sorted({k for _, kw in SETTINGS for k in kw})
    base = [{k: getattr(o, k) for k in names} for o in opts]
    compiled, rows = None, []
    for label, kw in SETTINGS:
        for o, b in zip(opts, base, strict=True):
            for k, v in {**b, **kw}.items():
                setattr(o, k, v)
        t, row = time.perf_counter(), {"setting": label, "options": kw}
        for k, c in enumerate(A.CLASSES):  # agree's seeds: seed 0 + the class's index
            states, actions = A.random_grasps(env, A.CLASSES[c], args.grasps, k)
            res, compiled = A.simulate(env, states, actions, 250, compiled)
            row[f"success_{c}"] = float(res["reward"].mean())
        row["mean_gap_to_jax"] = sum(rec[c]["success_jax"] - row[f"success_{c}"]
                                     for c in A.CLASSES) / len(A.CLASSES)
        row["wall_s"] = round(time.perf_counter() - t, 1)
        rows.append(row)
        print(f"{label}: " + " ".join(f"{c} {row[f'success_{c}']:.3f}" for c in A.CLASSES)
              + f"; mean gap to MJX-JAX {row['mean_gap_to_jax']:+.4f}", flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    jax_row = {f"success_{c}": rec[c]["success_jax"] for c in A.CLASSES}
    (out / "options.json").write_text(json.dumps(
        {"command": " ".join(["python", "experiments/native_options.py",
                               *(sys.argv[1:] if argv is None else argv)]),
         "grasps": args.grasps, "mjx_jax_recorded": jax_row, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
