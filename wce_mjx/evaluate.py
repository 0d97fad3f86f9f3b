"""`python -m wce_mjx.evaluate` (`make eval`): the five approaches of Table I on every block.

Every approach sees the same block placements (common random numbers: one placement key for
the whole evaluation) and, for the searches, the same sampling noise, so differences between
approaches are paired episode by episode. Per block `episodes` placements (paper: 100); every
seed of the run is evaluated on the same placements.

Statistics, per split (the catalog: train = 7 blocks, test = 11 blocks; an object set with
novel objects, `--blocks assets/novel.json`, adds a novel column; nothing trains or tunes on it):
- rate: the success rate over all episodes of the split and all seeds;
- ci95: the paper's interval 1.96 * sqrt(p (1 - p) / n), n = episodes of the split of ONE
  seed (the paper evaluates one agent), computed at the seed-mean rate;
- seed_mean / seed_std / seed_min / seed_max: the spread of the per-seed rates;
- paired test of DDPG-WCE against every other approach: exact McNemar test on the discordant
  episode pairs (same placement, same seed), two-sided; SL trained with fewer seeds
  (`--sl_seeds`, its seeds are DDPG's first) is paired over its seeds.

Writes `experiments/results/<run>/table1.md`, `table1.json`, `table1_per_block.csv` and
`table1_outcomes.npz` (every episode's outcome, for pairing runs: `wce_mjx.lab.compare`).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from wce_mjx import blocks, cli, params, runs, sharding
from wce_mjx.config import ConfigError, EvalConfig
from wce_mjx.env import GraspEnv
from wce_mjx.rollout import SEARCH_SWITCHES, Evaluator, make_episodes, split_mask

PAPER_TABLE1 = {  # (train %, train ci, test %, test ci), Table I of the paper
    "SL": (97.71, 1.11, 40.18, 2.90),
    "DDPG": (94.71, 1.66, 57.00, 2.93),
    "CE": (79.00, 3.02, 53.09, 2.95),
    "DDPG-CE": (97.00, 1.26, 60.73, 2.89),
    "DDPG-WCE": (97.57, 1.14, 62.91, 2.85),
}
APPROACHES = tuple(PAPER_TABLE1)
FEW_EPISODES = 20  # below this many episodes per block, Table I says it is a smoke test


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
        p = min(1.0, 2.0 * tail / 2.0**n)
    return {"a_only": n10, "b_only": n01, "discordant": n, "p_value": p}


def evaluate(env: Any, nets: Any, params: dict[str, Any], cfg: EvalConfig,
             approaches: tuple[str, ...], progress: bool = True,
             devices: int | None = None) -> dict[str, np.ndarray]:
    """Rewards [S, 18 * episodes] of every approach, on shared placements; the episode axis
    is split over `devices` devices (default: all). `cfg` is trusted to be valid
    (`EvalConfig.validate`; the command line validates its own)."""
    for a in approaches:
        if a not in APPROACHES and a not in SEARCH_SWITCHES:
            known = list(dict.fromkeys(APPROACHES + tuple(SEARCH_SWITCHES)))
            raise ConfigError(f"approaches: unknown approach {a!r}; known: {known}")
    ev = Evaluator(env, nets, params, cfg, sharding.mesh_for(devices))
    episodes = make_episodes(env, cfg)
    out = {}
    for a in tqdm(approaches, desc="approaches", disable=not progress):
        out[a] = ev.outcomes(ev.actions(a, episodes), episodes)
    out["_block_ids"] = episodes.block_ids
    return out


# ----------------------------------------------------------------------------- summaries


def summarise(rewards: dict[str, np.ndarray], reference: str = "DDPG-WCE",
              objects: blocks.ObjectSet | None = None) -> dict[str, Any]:
    """Per split of `objects` (default the catalog) and approach: rates, intervals, seed
    spread; paired tests vs `reference`."""
    objects = objects or blocks.load()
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


def table1_markdown(summary: dict[str, Any], meta: dict[str, Any]) -> str:
    lines = [f"# Table I: success rates ({meta.get('run', '')})", "",
             f"{meta.get('seeds', '?')} seed(s), {meta.get('episodes', '?')} episodes per block "
             f"per seed; card: {meta.get('card', '?')}; commit: {meta.get('commit', '?')}.",
             "Ours: mean over seeds +- the paper's 95% interval 1.96 sqrt(p(1-p)/n) (n = episodes "
             "of the split for one seed); [min, max] over seeds. Paired: exact McNemar test of "
             "DDPG-WCE against the approach, all seeds' episodes.", "", *unfinished_note(meta),
             "| Approach | Train (ours) | Test (ours) | Train (paper) | Test (paper) | "
             "Test paired vs DDPG-WCE |", "|---|---|---|---|---|---|"]
    novel = summary["splits"].get("novel")
    if novel:  # a set with novel objects: their own column and pairing, after the paper's
        lines[-2] += " Novel (ours) | Novel paired vs DDPG-WCE |"
        lines[-1] += "---|---|"
    episodes = meta.get("episodes")
    if isinstance(episodes, int) and episodes < FEW_EPISODES:
        lines[3:3] = [f"**{episodes} episodes per block: a smoke test, not a result.** One "
                      f"block's 95% interval at 50% success is +-"
                      f"{100 * ci95(0.5, episodes):.0f} points; compare with the paper only "
                      f"at its 100 episodes per block.", ""]
    tr, te = summary["splits"]["train"], summary["splits"]["test"]
    fewer = {a: r["seeds"] for a, r in tr.items() if r["seeds"] != meta.get("seeds", r["seeds"])}
    if fewer:
        lines.insert(4, "Seeds per approach where fewer: " + ", ".join(
            f"{a} {n} (paired over those)" for a, n in fewer.items()) + ".")
    for a in tr:
        def cell(r):
            return (f"{100 * r['seed_mean']:.2f} +- {100 * r['ci95']:.2f}% "
                    f"[{100 * r['seed_min']:.1f}, {100 * r['seed_max']:.1f}]")
        paper = PAPER_TABLE1.get(a)
        pp = (f"{paper[0]:.2f} +- {paper[1]:.2f}%", f"{paper[2]:.2f} +- {paper[3]:.2f}%") \
            if paper else ("", "")
        pt = te[a].get("paired_vs_DDPG-WCE")
        ptxt = (f"WCE-only {pt['b_only']}, {a}-only {pt['a_only']}, p = {pt['p_value']:.3g}"
                if pt else "")
        row = f"| {a} | {cell(tr[a])} | {cell(te[a])} | {pp[0]} | {pp[1]} | {ptxt} |"
        if novel:
            pn = novel[a].get("paired_vs_DDPG-WCE")
            row += (f" {cell(novel[a])} | " + (f"WCE-only {pn['b_only']}, {a}-only "
                                                f"{pn['a_only']}, p = {pn['p_value']:.3g}"
                                                if pn else "") + " |")
        lines.append(row)
    return "\n".join(lines) + "\n"


def write_results(out_dir: Path, name: str, summary: dict[str, Any], meta: dict[str, Any],
                  markdown: str, rewards: dict[str, np.ndarray] | None = None) -> None:
    """`{name}.json`, `.md`, `_per_block.csv` and, given the rewards, `{name}_outcomes.npz`."""
    out_dir.mkdir(parents=True, exist_ok=True)
    if rewards is not None:
        runs.save_outcomes(out_dir / f"{name}_outcomes.npz", rewards)
    (out_dir / f"{name}.json").write_text(json.dumps({"meta": meta, **summary}, indent=2))
    (out_dir / f"{name}.md").write_text(markdown)
    with (out_dir / f"{name}_per_block.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(summary["per_block"][0]))
        w.writeheader()
        w.writerows(summary["per_block"])


def load(run: str, objects: str | None = None) -> tuple[Any, Any, dict[str, Any], Path]:
    """(env, nets, params, run_dir) of a trained run; `objects`: evaluate on this object set
    instead of the run's own (the networks take any object: image in, grasp out)."""
    run_dir = runs.resolve_run(run)
    loaded = params.load(run_dir)
    env_cfg = loaded["config"].env
    if objects is not None:
        env_cfg = dataclasses.replace(env_cfg, objects=objects)
    return GraspEnv(env_cfg), loaded["nets"], loaded, run_dir


def meta_for(run_dir: Path, cfg: EvalConfig, seeds: int, wall_s: float,
             trained: dict[str, list[int]] | None = None) -> dict[str, Any]:
    """Provenance of an evaluation; `trained`: {phase: [iteration reached, iterations]}."""

    return {"run": run_dir.name, "episodes": cfg.episodes, "seeds": seeds, "wall_s": wall_s,
            "trained": trained or {}, "eval_config": cli.to_dict(cfg), **runs.provenance()}


def unfinished_note(meta: dict[str, Any]) -> list[str]:
    """A warning line for tables of a run whose phases did not reach their iterations."""
    short = [f"{p} at iteration {a} of {b}" for p, (a, b) in meta.get("trained", {}).items()
             if a < b]
    return [f"**Unfinished run**: {', '.join(short)}.", ""] if short else []


def add_run_args(parser: argparse.ArgumentParser) -> None:
    """--run, --blocks and --out, as every command that reads a trained run takes them."""
    parser.add_argument("--run", default="latest",
                        help="run folder (name under experiments/runs/, path, or 'latest')")
    parser.add_argument("--blocks", default=None, metavar="PATH",
                        help="object set file to evaluate on (README 'Bring your own "
                             "objects'; e.g. assets/novel.json adds a novel column); default: "
                             "the run's own set (the paper's 18 blocks)")
    parser.add_argument("--out", default=None,
                        help="results folder (default experiments/results/<run name>)")


def parse_run_args(parser: argparse.ArgumentParser, argv: list[str] | None,
                   check: Callable[[argparse.Namespace], None] | None = None
                   ) -> tuple[argparse.Namespace, EvalConfig, tuple[Any, Any, dict, Path]] | int:
    """The command line shared by evaluate and ablate: --run, --out, --devices,
    --distributed and every EvalConfig field. Bad input exits with a message (status 2)
    before anything is compiled; a missing or corrupt run returns status 1."""
    add_run_args(parser)
    sharding.add_device_args(parser)
    # the switches are set per approach / variant, so they are not flags here
    cli.add_config_args(parser, EvalConfig, skip=("search.actor_init", "search.weighted",
                                                  "search.record_best"))
    args = parser.parse_args(argv)
    sharding.setup(args)
    try:
        cfg = cli.apply(EvalConfig(), cli.overrides(args, EvalConfig))
        cfg.validate()
        sharding.resolve_devices(args.devices)
        if check is not None:
            check(args)
        if args.blocks is not None:
            blocks.load(args.blocks)  # a bad set file fails here, before any compile
        loaded = load(args.run, args.blocks)
    except (ConfigError, ValueError) as e:
        parser.error(str(e))
    except Exception as e:  # missing/corrupt checkpoints
        print(f"error: {e}", file=sys.stderr)
        return 1
    return args, cfg, loaded


def main(argv: list[str] | None = None) -> int:
    parser = cli.ArgumentParser(
        prog="python -m wce_mjx.evaluate",
        description="Evaluate SL, DDPG, CE, DDPG-CE and DDPG-WCE of a training run on every "
                    "object of its set (the paper's 18 blocks, or --blocks) (Table I); "
                    "writes experiments/results/<run>/table1.{md,json}, "
                    "table1_per_block.csv and table1_outcomes.npz (per-episode outcomes).")
    parser.add_argument("--approaches", default=",".join(APPROACHES),
                        help=f"comma-separated subset of {','.join(APPROACHES)}")

    def check(args: argparse.Namespace) -> None:
        bad = [a for a in args.approaches.split(",") if a and a not in APPROACHES]
        if bad:
            raise ConfigError(f"--approaches: unknown {bad}; known: {list(APPROACHES)}")

    parsed = parse_run_args(parser, argv, check)
    if isinstance(parsed, int):
        return parsed
    args, cfg, (env, nets, params, run_dir) = parsed
    approaches = tuple(a for a in args.approaches.split(",") if a)
    if "sl" not in params and "SL" in approaches and args.approaches == ",".join(APPROACHES):
        print(f"warning: {run_dir.name} has no SL parameters (train_sl=false, or the run "
              f"stopped before SL); evaluating the other approaches", file=sys.stderr)
        approaches = tuple(a for a in approaches if a != "SL")
    t0 = time.time()
    rewards = evaluate(env, nets, params, cfg, approaches, devices=args.devices)
    summary = summarise(rewards, objects=env.objects)
    seeds = max(int(v.shape[0]) for k, v in rewards.items() if not k.startswith("_"))
    meta = meta_for(run_dir, cfg, seeds, time.time() - t0, params.get("trained"))
    out_dir = Path(args.out) if args.out else runs.RESULTS / run_dir.name
    write_results(out_dir, "table1", summary, meta, table1_markdown(summary, meta), rewards)
    print(table1_markdown(summary, meta))
    print(f"wrote {out_dir}/table1.md, table1.json, table1_per_block.csv, table1_outcomes.npz "
          f"({time.time() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
