"""Issue 37's arms against today's DDPG-WCE: one arm's rows paired with another arm's row.

    python experiments/lcb_versus.py --dir experiments/results/lcb-cpu \
        --arm ens5-native --against native --against-row DDPG-WCE

Reads `<dir>/<arm>_outcomes.npz` and `<dir>/<against>_outcomes.npz`, written by
experiments/lcb_sweep.py for two arms at the same seeds, placements and search noise (the
same sets, `--episodes`), and pairs every row of `--arm` with `--against-row` of `--against`
episode by episode: per set and split the success of both and the exact McNemar test; per
object of the validation and novel sets the objects where the row is below the reference
with p < 0.05. Writes `<dir>/<arm>_vs_<against>.{md,json}`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from experiments.lcb_sweep import SETS  # noqa: E402  the sets it swept, with their splits
from wce_mjx import blocks, stats  # noqa: E402


def load(path: Path) -> dict[str, dict[str, np.ndarray]]:
    """{set: {row: rewards [S, E], '_block_ids': [E]}} of one arm's outcomes file."""
    z = np.load(path)
    out: dict[str, dict[str, np.ndarray]] = {}
    for key in z.files:
        name, row = key.split("/", 1)
        out.setdefault(name, {})[row] = z[key]
    return out


def compare(arm: dict, ref: dict, ref_row: str) -> dict:
    """Per set, split and row of `arm`: rates, McNemar against `ref[set][ref_row]`, and the
    objects (validation, novel) where the row is below the reference with p < 0.05."""
    res: dict = {}
    for name, (path, _, splits) in SETS.items():
        if name not in arm or name not in ref:
            continue
        ids = arm[name]["_block_ids"]
        if not np.array_equal(ids, ref[name]["_block_ids"]):
            raise SystemExit(f"{name}: the two arms' episodes differ (placements or sets)")
        objs = blocks.load(str(ROOT / path))
        base = ref[name][ref_row]
        res[name] = {}
        for row, r in arm[name].items():
            if row.startswith("_"):
                continue
            if r.shape != base.shape:
                raise SystemExit(f"{name}/{row}: {r.shape} episodes against {base.shape}")
            entry: dict = {}
            for s in splits:
                m = stats.split_mask(ids, s, objs)
                entry[s] = {"rate": float(r[:, m].mean()), "ref_rate": float(base[:, m].mean()),
                            **stats.mcnemar_exact(r[:, m], base[:, m])}
            below = []
            for b in objs.blocks:
                m = ids == b.id
                if b.split == "novel" and m.any():
                    t = stats.mcnemar_exact(r[:, m], base[:, m])
                    d = float(r[:, m].mean() - base[:, m].mean())
                    if d < 0 and t["p_value"] < 0.05:
                        below.append({"object": b.name, "delta": d, "p_value": t["p_value"]})
            entry["below_ref"] = below
            res[name][row] = entry
    return res


def markdown(arm: str, against: str, ref_row: str, res: dict) -> str:
    pct = lambda v: f"{100 * v:.1f}%"  # noqa: E731
    lines = [f"# {arm} against {against}'s {ref_row}", "",
             "Paired by episode (the same placements and search noise, all seeds): each row's "
             f"success, {against}'s {ref_row} after the slash, and the exact McNemar p.", "",
             "| row | held-out train | validation | Table I train | Table I test | novel | "
             "novel objects below (p<0.05) |", "|---|---|---|---|---|---|---|"]
    cell = lambda e: f"{pct(e['rate'])} / {pct(e['ref_rate'])} (p={e['p_value']:.2g})"  # noqa
    rows = list(next(iter(res.values())))
    for row in rows:
        h = res.get("heldout", {}).get(row, {})
        v = res.get("validation", {}).get(row, {})
        r = res.get("report", {}).get(row, {})
        below = ", ".join(f"{b['object']} ({100 * b['delta']:+.0f})"
                          for b in v.get("below_ref", []) + r.get("below_ref", [])) or "-"
        lines.append(" | ".join([f"| {row}", cell(h["train"]) if h else "-",
                                 cell(v["novel"]) if v else "-",
                                 cell(r["train"]) if r else "-", cell(r["test"]) if r else "-",
                                 cell(r["novel"]) if r else "-", below]) + " |")
    return "\n".join(lines) + "\n"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dir", required=True, help="lcb_sweep's output folder")
    p.add_argument("--arm", required=True)
    p.add_argument("--against", required=True)
    p.add_argument("--against-row", default="DDPG-WCE")
    args = p.parse_args()
    d = Path(args.dir)
    arm, ref = load(d / f"{args.arm}_outcomes.npz"), load(d / f"{args.against}_outcomes.npz")
    res = compare(arm, ref, args.against_row)
    stem = d / f"{args.arm}_vs_{args.against}"
    stem.with_suffix(".json").write_text(json.dumps(
        {"arm": args.arm, "against": args.against, "against_row": args.against_row,
         "command": " ".join(sys.argv), "sets": res}, indent=1))
    md = markdown(args.arm, args.against, args.against_row, res)
    stem.with_suffix(".md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
