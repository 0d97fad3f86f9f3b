"""Statistics of evaluation outcomes: success rates per split and block, the paper's interval,
paired tests, and the ROC AUC of a critic's scores.

Outcomes are rewards [S, E] (float 0/1, S seeds, E episodes) per approach, with the block id
of every episode in `_block_ids` [E] (`wce_mjx.evaluate.evaluate`). Per split of the object
set (the catalog: train = 7 blocks, test = 11 blocks; a set with novel objects adds "novel"):
- rate: the success rate over all episodes of the split and all seeds;
- ci95: the paper's interval 1.96 * sqrt(p (1 - p) / n), n = episodes of the split of ONE
  seed (the paper evaluates one agent), computed at the seed-mean rate;
- seed_mean / seed_std / seed_min / seed_max: the spread of the per-seed rates;
- paired test of a reference approach (DDPG-WCE) against every other: exact McNemar test on
  the discordant episode pairs (same placement, same seed), two-sided; an approach trained
  with fewer seeds (SL with `sl_seeds`, DDPG's first seeds) is paired over its seeds.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from wce_mjx import blocks


def ci95(p: float, n: int) -> float:
    """The paper's 95% normal interval half-width, 1.96 sqrt(p (1 - p) / n)."""
    return 1.96 * math.sqrt(max(p * (1 - p), 0.0) / n)


def mcnemar_exact(a: np.ndarray, b: np.ndarray) -> dict[str, float]:
    """Exact two-sided McNemar test of paired binary outcomes a, b (same shape)."""
    a, b = np.asarray(a, bool).ravel(), np.asarray(b, bool).ravel()
    n01 = int(np.sum(~a & b))  # b succeeded where a failed
    n10 = int(np.sum(a & ~b))
    n = n01 + n10
    if n == 0:
        p = 1.0
    else:
        k = min(n01, n10)
        tail = sum(math.comb(n, i) for i in range(k + 1))
        p = min(1.0, 2 * tail / 2**n)  # exact integers: 2.0**n overflows past 1,023 pairs
    return {"a_only": n10, "b_only": n01, "discordant": n, "p_value": p}


def roc_auc(score: np.ndarray, label: np.ndarray) -> float:
    """Area under the ROC curve (ties count half); nan when one class is absent."""
    score, label = np.asarray(score, np.float64), np.asarray(label) > 0.5
    pos, neg = int(label.sum()), int((~label).sum())
    if pos == 0 or neg == 0:
        return float("nan")
    _, tie, count = np.unique(score, return_inverse=True, return_counts=True)
    ranks = (np.cumsum(count) - (count - 1) / 2)[tie]  # 1-based ranks, averaged over ties
    return float((ranks[label].sum() - pos * (pos + 1) / 2) / (pos * neg))


def split_mask(block_ids: np.ndarray, split: str, objects: blocks.ObjectSet) -> np.ndarray:
    """Which entries of block_ids [E] are objects of `split` in `objects`."""
    return np.isin(block_ids, objects.split_ids(split))


def summarise(rewards: dict[str, np.ndarray], objects: blocks.ObjectSet,
              reference: str = "DDPG-WCE") -> dict[str, Any]:
    """Per split of `objects` and approach: rates, intervals, seed spread; paired tests vs
    `reference`. Also 'per_block': one row per block, approach and seed (successes,
    episodes, rate)."""
    ids = rewards["_block_ids"]
    names = [k for k in rewards if not k.startswith("_")]
    out: dict[str, Any] = {"splits": {}, "per_block": []}
    for split in objects.splits:
        m = split_mask(ids, split, objects)
        if not m.any():
            continue
        rows = {}
        for a in names:
            r = rewards[a][:, m]  # [S, n]
            per_seed = r.mean(axis=1)
            p = float(per_seed.mean())
            rows[a] = {"rate": float(r.mean()), "ci95": ci95(p, int(m.sum())),
                       "seed_mean": p, "seed_std": float(per_seed.std()),
                       "seed_min": float(per_seed.min()), "seed_max": float(per_seed.max()),
                       "per_seed": [float(x) for x in per_seed], "episodes_per_seed": int(m.sum()),
                       "seeds": int(r.shape[0])}
            if reference in rewards and a != reference:  # over the seeds both have (SL
                k = min(len(rewards[a]), len(rewards[reference]))  # may have fewer: the first)
                rows[a]["paired_vs_" + reference] = mcnemar_exact(rewards[a][:k, m],
                                                                  rewards[reference][:k, m])
        out["splits"][split] = rows
    for b in objects.blocks:
        m = ids == b.id
        if not m.any():
            continue
        for a in names:
            r = rewards[a][:, m]
            for s in range(r.shape[0]):
                out["per_block"].append({"block": b.id, "name": b.name, "split": b.split,
                                         "approach": a, "seed_index": s,
                                         "successes": int(r[s].sum()), "episodes": int(m.sum()),
                                         "rate": float(r[s].mean())})
    return out


def per_block_rates(rewards: dict[str, np.ndarray], objects: blocks.ObjectSet
                    ) -> dict[str, dict[int, float]]:
    """{approach: {block id: success rate over all seeds and episodes}} per object of
    `objects`."""
    ids = rewards["_block_ids"]
    return {v: {b.id: float(rewards[v][:, ids == b.id].mean()) for b in objects.blocks}
            for v in rewards if not v.startswith("_")}
