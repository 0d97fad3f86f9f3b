"""Issue 37's arms: DDPG-WCE over an ensemble critic's lower bound, swept at evaluation.

    python experiments/lcb_sweep.py --arm ens5 --runs check-ens5-s0,check-ens5-s1 \
        --kappas 0,0.5,1,2 --anchors 0,1 --out experiments/results/lcb-cpu

For one arm (its seeds' runs, evaluated together: `params.load_runs`) and every object set
below, the actor (DDPG), the paper's DDPG-WCE and DDPG-WCE-LCB at every (lcb_kappa,
lcb_anchor) of the sweep, on the same placements and search noise, 20 episodes per object:

  heldout     the training blocks of assets/blocks.json at placement seed 31,337 (placements
              neither training nor Table I uses): to decide on, with
  validation  assets/validation.json (8 shapes made to decide on);
  report      assets/novel.json at Table I's placements: Table I's train and test columns and
              the novel column, reported and never decided on.

Writes <out>/<arm>.json (every outcome's success per set, approach and object; per object
and set exact McNemar tests, paired over all seeds' episodes, of each LCB row against
DDPG-WCE and against the actor) and <out>/<arm>.md. One Evaluator per set: the actor and
DDPG-WCE are computed once and every LCB row reuses their placements.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from wce_mjx import evaluate, evaluator, runs, stats  # noqa: E402
from wce_mjx.config import EvalConfig  # noqa: E402

SETS = {  # name -> (object set, placement seed, splits to read)
    "heldout": ("assets/blocks.json", evaluator.PROGRESS_PLACEMENT_SEED, ("train",)),
    "validation": ("assets/validation.json", 2024, ("novel",)),
    "report": ("assets/novel.json", 2024, ("train", "test", "novel")),
}


def lcb_name(kappa: float, anchor: float) -> str:
    return f"LCB k={kappa:g} a={anchor:g}"


def evaluate_set(run_dirs: tuple[Path, ...], objects: str, placement_seed: int,
                 combos: list[tuple[float, float]], episodes: int,
                 physics: str | None = None) -> dict:
    env, nets, params, _ = evaluate.load(run_dirs, objects, physics)
    cfg = EvalConfig(episodes=episodes, placement_seed=placement_seed)
    ev = evaluator.Evaluator(env, nets, params, cfg)
    eps = evaluator.make_episodes(env, cfg)
    out = {}
    for name in ("DDPG", "DDPG-WCE"):
        out[name] = ev.outcomes(ev.actions(name, eps), eps)
    for kappa, anchor in combos:
        ev.cfg = dataclasses.replace(cfg, lcb_kappa=kappa, lcb_anchor=anchor)
        out[lcb_name(kappa, anchor)] = ev.outcomes(ev.actions(evaluator.LCB, eps), eps)
    return {"rewards": out, "block_ids": eps.block_ids, "objects": env.objects}


def per_object(res: dict, splits: tuple[str, ...]) -> dict:
    """{approach: {object name: rate}}, split means, and per-object McNemar tests of each LCB
    row against DDPG-WCE and against the actor."""
    objs, ids, rew = res["objects"], res["block_ids"], res["rewards"]
    rows: dict = {"rate": {}, "split": {}, "vs_actor": {}, "vs_wce": {}}
    for a, r in rew.items():
        rows["rate"][a] = {b.name: float(r[:, ids == b.id].mean()) for b in objs.blocks
                           if b.split in splits and (ids == b.id).any()}
        rows["split"][a] = {s: float(r[:, stats.split_mask(ids, s, objs)].mean())
                            for s in splits}
        refs = (("DDPG", "vs_actor"), ("DDPG-WCE", "vs_wce")) if a.startswith("LCB") else (
            (("DDPG", "vs_actor"),) if a != "DDPG" else ())
        if refs:
            for ref, key in refs:
                rows[key][a] = {}
                for b in objs.blocks:
                    m = ids == b.id
                    if b.split in splits and m.any():
                        t = stats.mcnemar_exact(r[:, m], rew[ref][:, m])
                        rows[key][a][b.name] = {**t, "delta": float(r[:, m].mean()
                                                                     - rew[ref][:, m].mean())}
                m = np.isin(ids, [b.id for b in objs.blocks if b.split in splits])
                rows[key][a]["_all"] = stats.mcnemar_exact(r[:, m], rew[ref][:, m])
    return rows


def markdown(arm: str, report: dict) -> str:
    pct = lambda v: f"{100 * v:.1f}%"  # noqa: E731
    lines = [f"# {arm}: DDPG-WCE-LCB swept ({report['meta']['runs']})", "",
             f"{report['meta']['episodes']} episodes per object per seed; machine "
             f"{report['meta']['card']}; commit {report['meta']['commit']}.",
             "Columns: held-out placements of the training blocks; the validation shapes "
             "(mean, and the shapes where the row is below its actor with p < 0.05, paired "
             "McNemar per shape); Table I's train / test blocks and novel.json's novel "
             "objects (reported, not decided on).", "",
             "| row | held-out train | validation | below actor (p<0.05) | Table I train / test | "
             "novel | novel below actor |", "|---|---|---|---|---|---|---|"]
    empty = {"rate": {}, "split": {}, "vs_actor": {}, "vs_wce": {}}
    h, v, r = (report["sets"].get(k, empty) for k in ("heldout", "validation", "report"))
    pct_of = lambda sres, a, s: (pct(sres["split"][a][s])  # noqa: E731
                                 if a in sres["split"] else "-")

    def below(sres: dict, a: str) -> str:
        hits = [f"{obj} ({100 * t['delta']:+.0f}, p={t['p_value']:.2g})"
                for obj, t in sres["vs_actor"].get(a, {}).items()
                if obj != "_all" and t["delta"] < 0 and t["p_value"] < 0.05]
        return ", ".join(hits) or ("-" if a != "DDPG" else "")

    rows = next(iter(report["sets"].values()))["rate"]  # the sets not swept: "-"
    for a in rows:
        lines.append(f"| {a} | {pct_of(h, a, 'train')} | {pct_of(v, a, 'novel')} | "
                     f"{below(v, a)} | {pct_of(r, a, 'train')} / {pct_of(r, a, 'test')} | "
                     f"{pct_of(r, a, 'novel')} | {below(r, a)} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--arm", required=True, help="the arm's name (file names)")
    p.add_argument("--runs", required=True, help="the arm's seeds' runs, comma-separated")
    p.add_argument("--kappas", default="0,0.5,1,2")
    p.add_argument("--anchors", default="0,1")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--sets", default=",".join(SETS))
    p.add_argument("--physics", default=None, choices=("jax", "native", "warp"),
                   help="simulate the grasps in this physics (EnvConfig.impl; default: the "
                        "runs' own)")
    p.add_argument("--out", required=True)
    args = p.parse_args()
    run_dirs = runs.resolve_runs(args.runs)
    combos = [(float(k), float(a)) for k in args.kappas.split(",") if k
              for a in args.anchors.split(",") if a]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    report = {"meta": {"arm": arm_meta(args, run_dirs), **runs.provenance(),
                       "runs": runs.runs_name(run_dirs), "episodes": args.episodes,
                       "physics": args.physics or "the runs' own",
                       "command": " ".join(sys.argv)}, "sets": {}}
    t0 = time.time()
    outcomes = {}
    for name in [s for s in args.sets.split(",") if s]:
        objects, seed, splits = SETS[name]
        res = evaluate_set(run_dirs, objects, seed, combos, args.episodes, args.physics)
        report["sets"][name] = per_object(res, splits)
        outcomes.update({f"{name}/{a}": r for a, r in res["rewards"].items()})
        outcomes[f"{name}/_block_ids"] = res["block_ids"]
        print(f"{name}: done after {time.time() - t0:.0f} s", flush=True)
        report["meta"]["wall_s"] = time.time() - t0
        (out / f"{args.arm}.json").write_text(json.dumps(report, indent=1))
        np.savez(out / f"{args.arm}_outcomes.npz", **outcomes)
    md = markdown(args.arm, report)
    (out / f"{args.arm}.md").write_text(md)
    print(md)
    return 0


def arm_meta(args: argparse.Namespace, run_dirs: tuple[Path, ...]) -> dict:
    cfg = json.loads((run_dirs[0] / "config.json").read_text())
    return {"name": args.arm, "critic_ensemble": cfg.get("net", {}).get("critic_ensemble", 1),
            "critic_bootstrap": cfg.get("ddpg", {}).get("critic_bootstrap", 1.0),
            "kappas": args.kappas, "anchors": args.anchors}


if __name__ == "__main__":
    sys.exit(main())
