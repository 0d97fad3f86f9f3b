"""Two arms of the CPU learning check paired episode by episode on their Table I.

    python experiments/check_versus.py --arm ens5 --against default --seeds 0,1
    python experiments/check_versus.py --arm default \
        --against experiments/results/learning-check/cross-physics/default-s{seed}-in-mjx

An arm given as a path with "{seed}" is that folder per seed (any `wce_mjx.evaluate` output
on the same placements, e.g. the same runs evaluated in another physics).

Both arms' Table I (`experiments/results/learning-check/check-<arm>-s<seed>/table1_outcomes.npz`)
use the same placements (EvalConfig.placement_seed) and block order, so episode k of one is
episode k of the other. Per approach and split (the paper's training and test blocks): the
success of both, over all the seeds' episodes, and the exact McNemar test. Prints markdown.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from wce_mjx import blocks, report, stats  # noqa: E402

CHECK = ROOT / "experiments" / "results" / "learning-check"


def outcomes(arm: str, seeds: list[int]) -> dict[str, np.ndarray]:
    """{approach: rewards [S, E], '_block_ids': [E]} of one arm over `seeds`."""
    folder = ((lambda s: ROOT / arm.format(seed=s)) if "{seed}" in arm
              else (lambda s: CHECK / f"check-{arm}-s{s}"))
    runs = [report.load_outcomes(folder(s) / "table1_outcomes.npz") for s in seeds]
    ids = runs[0]["_block_ids"]
    if any(not np.array_equal(r["_block_ids"], ids) for r in runs):
        raise SystemExit(f"{arm}: the seeds' Table I episodes differ in their blocks")
    return {"_block_ids": ids, **{a: np.concatenate([r[a] for r in runs])
                                  for a in runs[0] if a != "_block_ids"}}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--arm", required=True)
    p.add_argument("--against", default="default")
    p.add_argument("--seeds", default="0,1")
    args = p.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",") if s]
    a, b = outcomes(args.arm, seeds), outcomes(args.against, seeds)
    if not np.array_equal(a["_block_ids"], b["_block_ids"]):
        raise SystemExit("the two arms' Table I episodes are not the same placements")
    objs = blocks.paper()
    print(f"# {args.arm} against {args.against}, Table I of the CPU learning check, seeds "
          f"{args.seeds} (paired by episode, exact McNemar)\n")
    print(f"| approach | split | {args.arm} | {args.against} | {args.arm}-only | "
          f"{args.against}-only | p |\n|---|---|---|---|---|---|---|")
    for name in (k for k in a if k != "_block_ids" and k in b):
        for split in ("train", "test"):
            m = stats.split_mask(a["_block_ids"], split, objs)
            x, y = a[name][:, m].ravel(), b[name][:, m].ravel()
            t = stats.mcnemar_exact(x, y)
            print(f"| {name} | {split} | {100 * x.mean():.1f}% | {100 * y.mean():.1f}% | "
                  f"{t['a_only']:.0f} | {t['b_only']:.0f} | {t['p_value']:.2g} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
