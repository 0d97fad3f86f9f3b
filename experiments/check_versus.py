"""Two arms of the CPU learning check paired episode by episode on their Table I.

    python experiments/check_versus.py --arm ens5 --against default --seeds 0,1
    python experiments/check_versus.py --arm default \
        --against experiments/results/learning-check/cross-physics/default-s{seed}-in-mjx
    python experiments/check_versus.py --blocks assets/novel.json --seeds 0,1,2,3 \
        --arm 'experiments/results/sit-explore-gpu-s{seed}' --against experiments/results/paper

An arm given as a path with "{seed}" is that folder per seed (any `wce_mjx.evaluate` output
on the same placements, e.g. the same runs evaluated in another physics); a path without it
is one evaluation of several seeds (its table1.json's meta names them: seed_ids), of which
the given seeds are taken; several such folders joined by "," are one arm whose seeds come from
whichever folder evaluated them. `--arm_row` / `--against_row` pair one row of each arm (e.g.
DDPG-WCE-wide against DDPG-WCE) instead of every row the two have in common. `--blocks` is
the object set the arms were evaluated on (default the paper's catalog; `assets/novel.json`
adds the novel split).

Both arms' Table I (`experiments/results/learning-check/check-<arm>-s<seed>/table1_outcomes.npz`)
use the same placements (EvalConfig.placement_seed) and block order, so episode k of one is
episode k of the other. Per approach and split (the paper's training and test blocks): the
success of both, over all the seeds' episodes, and the exact McNemar test. Prints markdown.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from wce_mjx import blocks, report, stats  # noqa: E402

CHECK = ROOT / "experiments" / "results" / "learning-check"


def _seed_rows(folder: Path, seeds: list[int]) -> list[dict[str, np.ndarray]]:
    """One evaluation of several seeds -> one {approach: [1, E]} per seed of `seeds`."""
    ids = json.loads((folder / "table1.json").read_text())["meta"].get("seed_ids")
    missing = [s for s in seeds if s not in (ids or [])]
    if missing:
        raise SystemExit(f"{folder}: evaluated seeds {ids}, not {missing}")
    out = report.load_outcomes(folder / "table1_outcomes.npz")
    return [{a: (v if a == "_block_ids" else v[ids.index(s)][None]) for a, v in out.items()}
            for s in seeds]


def outcomes(arm: str, seeds: list[int]) -> dict[str, np.ndarray]:
    """{approach: rewards [S, E], '_block_ids': [E]} of one arm over `seeds`."""
    folders = [ROOT / f for f in arm.split(",")]
    if "{seed}" not in arm and all((f / "table1.json").exists() for f in folders):
        ids = {f: json.loads((f / "table1.json").read_text())["meta"].get("seed_ids") or []
               for f in folders}
        where = {s: next((f for f in folders if s in ids[f]), None) for s in seeds}
        if None in where.values():
            missing = [s for s, f in where.items() if f is None]
            raise SystemExit(f"{arm}: no folder evaluated seeds {missing} (they have {ids})")
        row: dict[int, dict[str, np.ndarray]] = {}
        for f in folders:  # each folder read once, for the seeds taken from it
            mine = [s for s in seeds if where[s] == f]
            if mine:
                row.update(zip(mine, _seed_rows(f, mine), strict=True))
        runs = [row[s] for s in seeds]
    else:
        folder = ((lambda s: ROOT / arm.format(seed=s)) if "{seed}" in arm
                  else (lambda s: CHECK / f"check-{arm}-s{s}"))
        runs = [report.load_outcomes(folder(s) / "table1_outcomes.npz") for s in seeds]
    return stack(runs, arm)


def stack(runs: list[dict[str, np.ndarray]], what: str) -> dict[str, np.ndarray]:
    """Outcome dicts of the same placements ({row: [S_i, E], '_block_ids': [E]}) -> one, their
    seeds concatenated in order."""
    ids = runs[0]["_block_ids"]
    if any(not np.array_equal(r["_block_ids"], ids) for r in runs):
        raise SystemExit(f"{what}: the seeds' Table I episodes differ in their blocks")
    return {"_block_ids": ids, **{a: np.concatenate([r[a] for r in runs])
                                  for a in runs[0] if a != "_block_ids"}}


def _label(arm: str) -> str:
    """A short column name for an arm: its folder's name without the seed part."""
    if "," in arm:  # several folders of one arm: their common parent
        arm = os.path.commonpath(arm.split(","))
    parts = [x for x in Path(arm).parts if "{seed}" not in x]
    return parts[-1] if parts else arm


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--arm", required=True)
    p.add_argument("--against", default="default")
    p.add_argument("--seeds", default="0,1")
    p.add_argument("--blocks", default=None,
                   help="the object set both arms were evaluated on (default: the paper's)")
    p.add_argument("--arm_row", default=None, help="pair only this row of the arm ...")
    p.add_argument("--against_row", default=None, help="... with this row of --against")
    args = p.parse_args(argv)
    if (args.arm_row is None) != (args.against_row is None):
        raise SystemExit("--arm_row and --against_row go together")
    seeds = [int(s) for s in args.seeds.split(",") if s]
    a, b = outcomes(args.arm, seeds), outcomes(args.against, seeds)
    if not np.array_equal(a["_block_ids"], b["_block_ids"]):
        raise SystemExit("the two arms' Table I episodes are not the same placements")
    objs = blocks.load(args.blocks) if args.blocks else blocks.paper()
    la, lb = _label(args.arm), _label(args.against)
    print(f"# {la} ({args.arm}) against {lb} ({args.against}), Table I, seeds {args.seeds} "
          f"(paired by episode, exact McNemar over all the seeds' episodes)\n")
    print(f"| approach | split | {la} | {lb} | per seed ({la}/{lb}) | {la}-only | {lb}-only | p |"
          f"\n|---|---|---|---|---|---|---|---|")
    pairs = ([(args.arm_row, args.against_row)] if args.arm_row
             else [(k, k) for k in a if k != "_block_ids" and k in b])
    for ra, rb in pairs:
        if ra not in a or rb not in b:
            raise SystemExit(f"no row {ra!r} in {args.arm} or {rb!r} in {args.against}")
        name = ra if ra == rb else f"{ra} vs {rb}"
        for split in objs.splits:
            m = stats.split_mask(a["_block_ids"], split, objs)
            if not m.any():
                continue
            x, y = a[ra][:, m], b[rb][:, m]
            t = stats.mcnemar_exact(x.ravel(), y.ravel())
            per = ", ".join(f"{100 * u:.1f}/{100 * v:.1f}"
                            for u, v in zip(x.mean(1), y.mean(1), strict=True))
            print(f"| {name} | {split} | {100 * x.mean():.1f}% | {100 * y.mean():.1f}% | {per} | "
                  f"{t['a_only']:.0f} | {t['b_only']:.0f} | {t['p_value']:.2g} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
