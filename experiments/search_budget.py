"""A wider DDPG-WCE search against the default one, paired by episode (issue 37).

    python experiments/search_budget.py --dir experiments/results/search-budget-cpu \
        --base report-base --arm report-i5p256var25 --blocks assets/novel.json

Both folders are `wce_mjx.evaluate` outputs of the same runs on the same placements (or one
folder twice); the base holds DDPG (the actor) too; the arm's row is `--arm_row` (DDPG-WCE, or
DDPG-WCE-wide for a folder that holds both rows). Per split and per object: the arm's row
against the base's DDPG-WCE and against the actor, exact McNemar over all the seeds'
episodes. Prints markdown. A folder given as several names joined by "," is their seeds in
that order (give base and arm the same list, so that their seeds pair).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from check_versus import stack  # noqa: E402  (this script's folder is on sys.path)

from wce_mjx import blocks, report, stats  # noqa: E402


def _load(d: Path, names: str) -> dict[str, np.ndarray]:
    """{row: rewards [S, E], '_block_ids': [E]}: the seeds of the folders `names` (","), in
    order."""
    return stack([report.load_outcomes(d / n / "table1_outcomes.npz") for n in names.split(",")],
                 names)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dir", required=True)
    p.add_argument("--base", required=True)
    p.add_argument("--arm", required=True)
    p.add_argument("--blocks", required=True)
    p.add_argument("--arm_row", default="DDPG-WCE")
    args = p.parse_args(argv)
    d = ROOT / args.dir
    base, arm = _load(d, args.base), _load(d, args.arm)[args.arm_row]
    ids, wce, actor = base["_block_ids"], base["DDPG-WCE"], base["DDPG"]
    objs = blocks.load(args.blocks)
    print(f"# {args.arm}'s {args.arm_row} against {args.base}'s DDPG-WCE ({args.blocks}; paired "
          f"by episode, exact McNemar)\n")
    print("| split / object | actor | DDPG-WCE (base) | DDPG-WCE (arm) | arm vs base: "
          "arm-only, base-only, p | arm vs actor: p |\n|---|---|---|---|---|---|")
    groups = [(s, stats.split_mask(ids, s, objs)) for s in objs.splits]
    groups += [(b.name, ids == b.id) for b in objs.blocks]
    for name, m in groups:
        if not m.any():
            continue
        t = stats.mcnemar_exact(arm[:, m].ravel(), wce[:, m].ravel())
        ta = stats.mcnemar_exact(arm[:, m].ravel(), actor[:, m].ravel())
        below = " (below)" if arm[:, m].mean() < actor[:, m].mean() else ""
        print(f"| {name} | {100 * actor[:, m].mean():.1f}% | {100 * wce[:, m].mean():.1f}% | "
              f"{100 * arm[:, m].mean():.1f}% | {t['a_only']:.0f}, {t['b_only']:.0f}, "
              f"p = {t['p_value']:.2g} | {ta['p_value']:.2g}{below} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
