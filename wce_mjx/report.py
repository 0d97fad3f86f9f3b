"""Result files of an evaluation: Table I (beside the paper's) and the ablation as markdown,
every statistic as JSON, one CSV row per block, approach and seed, and every episode's
outcome (`{name}_outcomes.npz`, for pairing runs: `wce_mjx.lab.compare`), each stamped with
its provenance (`meta_for`: run, episodes, seeds, card, commit, date).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

from wce_mjx import blocks, cli, runs, stats
from wce_mjx.config import EvalConfig

PAPER_TABLE1 = {  # (train %, train ci, test %, test ci), Table I of the paper
    "SL": (97.71, 1.11, 40.18, 2.90),
    "DDPG": (94.71, 1.66, 57.00, 2.93),
    "CE": (79.00, 3.02, 53.09, 2.95),
    "DDPG-CE": (97.00, 1.26, 60.73, 2.89),
    "DDPG-WCE": (97.57, 1.14, 62.91, 2.85),
}
FEW_EPISODES = 20  # below this many episodes per block, Table I says it is a smoke test
ABLATION_LABELS = {"DDPG-WCE": "WCE", "CE": "CE"}  # the ablation's names where they differ


def save_outcomes(path: Path, rewards: dict[str, np.ndarray]) -> None:
    """Per-episode outcomes: each approach -> uint8 [S, E] (float32 if a reward is not 0/1),
    and `_block_ids` int32 [E]. Two runs evaluated with the same EvalConfig (and env) share
    the placements, so their episodes pair up index by index (`wce_mjx.lab.compare`)."""
    arrays = {}
    for k, v in rewards.items():
        v = np.asarray(v)
        if k == "_block_ids":
            arrays[k] = v.astype(np.int32)
        else:
            arrays[k] = v.astype(np.uint8) if np.isin(v, (0, 1)).all() else v.astype(np.float32)
    np.savez_compressed(path, **arrays)


def load_outcomes(path: Path | str) -> dict[str, np.ndarray]:
    """The rewards written by `save_outcomes` (approach -> [S, E], `_block_ids` -> [E])."""
    with np.load(path, allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


def meta_for(run_dirs: Path | tuple[Path, ...], cfg: EvalConfig, params: dict[str, Any],
             wall_s: float, physics: str | None = None, objects: str | None = None
             ) -> dict[str, Any]:
    """Provenance of an evaluation of one run or of several runs of one experiment
    (`params`: what `params.load_runs` gave): the run's name, the seeds evaluated, how far
    each phase trained ({phase: [iteration reached, iterations]}), card, date, commit;
    `physics`: the EnvConfig.impl that simulated the evaluation's grasps, recorded (and
    named in the tables) where it is not the one the run trained with; `objects`: the object
    set evaluated on (`EnvConfig.objects`), likewise recorded where it is not the run's own
    (e.g. a run trained on assets/polycubes.json evaluated on the catalog: `lab.compare` pairs
    it with the catalog's runs)."""
    dirs = (run_dirs,) if isinstance(run_dirs, Path) else tuple(run_dirs)
    seeds = list(params.get("seeds", []))
    out = {"run": runs.runs_name(dirs), "episodes": cfg.episodes, "seeds": len(seeds),
           "seed_ids": seeds, "sl_seed_ids": list(params.get("sl_seeds", [])),
           "wall_s": wall_s, "trained": params.get("trained", {}),
           "eval_config": cli.to_dict(cfg), **runs.provenance()}
    if len(dirs) > 1:
        out["runs"] = [d.name for d in dirs]
    trained_with = params["config"].env.impl if "config" in params else None
    if physics is not None and physics != trained_with:
        out["physics"] = {"impl": physics, "trained_with": trained_with}
    trained_on = params["config"].env.objects if "config" in params else None
    if (objects is not None and trained_on is not None
            and blocks.resolve(objects) != blocks.resolve(trained_on)):
        out["objects"] = {"set": objects, "trained_with": trained_on}
    return out


def _physics(meta: dict[str, Any]) -> str:
    """' Grasps simulated with X (the run trained with Y).' where they differ, else ''."""
    ph, ob = meta.get("physics"), meta.get("objects")
    return ((f" Grasps simulated with impl {ph['impl']} (the run trained with "
             f"{ph['trained_with']}).") if ph else "") + (
        (f" Objects: {ob['set']} (the run trained on {ob['trained_with'] or 'the catalog'}).")
        if ob else "")


def _seeds(meta: dict[str, Any]) -> str:
    """'3 seed(s) (0, 1, 2)', with the runs they came from when there were several."""
    ids = meta.get("seed_ids")
    text = f"{meta.get('seeds', '?')} seed(s)" + (f" ({', '.join(map(str, ids))})" if ids else "")
    if meta.get("runs"):
        text += f" from the runs {', '.join(meta['runs'])}"
    return text


def unfinished_note(meta: dict[str, Any]) -> list[str]:
    """A warning line for tables of a run whose phases did not reach their iterations."""
    short = [f"{p} at iteration {a} of {b}" for p, (a, b) in meta.get("trained", {}).items()
             if a < b]
    return [f"**Unfinished run**: {', '.join(short)}.", ""] if short else []


def table1_markdown(summary: dict[str, Any], meta: dict[str, Any]) -> str:
    """Table I as markdown: ours beside the paper's, per split, with the paired tests
    (`summary` from `stats.summarise`, `meta` from `meta_for`). The paper's columns come with
    the catalog's splits (train and test); a set without them (e.g. novel objects alone)
    gets its own splits' columns only."""
    splits = summary["splits"]
    paper_cols = "train" in splits and "test" in splits
    head = ["| Approach |", "|---|"]
    if paper_cols:
        head[0] += " Train (ours) | Test (ours) | Train (paper) | Test (paper) | "
        head[0] += "Test paired vs DDPG-WCE |"
        head[1] += "---|---|---|---|---|"
    extra = [sp for sp in splits if sp not in ("train", "test") or not paper_cols]
    for sp in extra:  # e.g. novel objects: their own column and pairing, after the paper's
        head[0] += f" {sp.capitalize()} (ours) | {sp.capitalize()} paired vs DDPG-WCE |"
        head[1] += "---|---|"
    lines = [f"# Table I: success rates ({meta.get('run', '')})", "",
             f"{_seeds(meta)}, {meta.get('episodes', '?')} episodes per block "
             f"per seed; card: {meta.get('card', '?')}; commit: {meta.get('commit', '?')}."
             f"{_physics(meta)}",
             "Ours: mean over seeds +- the paper's 95% interval 1.96 sqrt(p(1-p)/n) (n = episodes "
             "of the split for one seed); [min, max] over seeds. Paired: exact McNemar test of "
             "DDPG-WCE against the approach, all seeds' episodes.", "", *unfinished_note(meta),
             *head]
    episodes = meta.get("episodes")
    if isinstance(episodes, int) and episodes < FEW_EPISODES:
        lines[3:3] = [f"**{episodes} episodes per block: a smoke test, not a result.** One "
                      f"block's 95% interval at 50% success is +-"
                      f"{100 * stats.ci95(0.5, episodes):.0f} points; compare with the paper only "
                      f"at its 100 episodes per block.", ""]
    first = next(iter(splits.values()))
    fewer = {a: r["seeds"] for a, r in first.items()
             if r["seeds"] != meta.get("seeds", r["seeds"])}
    if fewer:
        lines.insert(4, "Seeds per approach where fewer: " + ", ".join(
            f"{a} {n} (paired over those)" for a, n in fewer.items()) + ".")

    def cell(r: dict[str, Any]) -> str:
        return (f"{100 * r['seed_mean']:.2f} +- {100 * r['ci95']:.2f}% "
                f"[{100 * r['seed_min']:.1f}, {100 * r['seed_max']:.1f}]")

    def paired(a: str, r: dict[str, Any]) -> str:
        pt = r.get("paired_vs_DDPG-WCE")
        return (f"WCE-only {pt['b_only']}, {a}-only {pt['a_only']}, p = {pt['p_value']:.3g}"
                if pt else "")

    for a in first:
        row = f"| {a} |"
        if paper_cols:
            tr, te = splits["train"][a], splits["test"][a]
            paper = PAPER_TABLE1.get(a)
            pp = (f"{paper[0]:.2f} +- {paper[1]:.2f}%", f"{paper[2]:.2f} +- {paper[3]:.2f}%") \
                if paper else ("", "")
            row += f" {cell(tr)} | {cell(te)} | {pp[0]} | {pp[1]} | {paired(a, te)} |"
        for sp in extra:
            row += f" {cell(splits[sp][a])} | {paired(a, splits[sp][a])} |"
        lines.append(row)
    return "\n".join(lines) + "\n"


def ablation_markdown(summary: dict[str, Any], meta: dict[str, Any]) -> str:
    """The ablation (Figs. 4, 5) as a markdown table: one row per variant of `summary`, in
    its order, one column per split."""
    r = meta["eval_config"]["search"]["iterations"]
    lines = [f"# Ablation of WCE ({meta['run']}): R = {r}",
             "", f"{_seeds(meta)}, {meta['episodes']} episodes per block; card: "
             f"{meta['card']}; commit: {meta['commit']}.{_physics(meta)}", "",
             *unfinished_note(meta),
             "| Variant | " + " | ".join(s.capitalize() for s in summary["splits"]) + " |",
             "|---|" + "---|" * len(summary["splits"])]
    for v in next(iter(summary["splits"].values())):
        cells = [f"{100 * s[v]['seed_mean']:.2f} +- {100 * s[v]['ci95']:.2f}%"
                 for s in summary["splits"].values()]
        lines.append(f"| {ABLATION_LABELS.get(v, v)} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_results(out_dir: Path, name: str, summary: dict[str, Any], meta: dict[str, Any],
                  markdown: str, rewards: dict[str, np.ndarray] | None = None) -> None:
    """`{name}.json`, `.md`, `_per_block.csv` and, given the rewards, `{name}_outcomes.npz`."""
    out_dir.mkdir(parents=True, exist_ok=True)
    if rewards is not None:
        save_outcomes(out_dir / f"{name}_outcomes.npz", rewards)
    (out_dir / f"{name}.json").write_text(json.dumps({"meta": meta, **summary}, indent=2))
    (out_dir / f"{name}.md").write_text(markdown)
    with (out_dir / f"{name}_per_block.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(summary["per_block"][0]))
        w.writeheader()
        w.writerows(summary["per_block"])
