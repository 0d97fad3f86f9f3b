"""`python -m wce_mjx.lab.compare`: evaluated runs side by side (e.g. the modes of search inside
training).

Each run is given as `LABEL=RESULTS_DIR`: a folder written by `wce_mjx.evaluate` (table1.json
and table1_outcomes.npz) and the run's metrics.jsonl, found in RESULTS_DIR (the experiment
scripts copy it there), else in experiments/runs/<run>/, else where `--metrics LABEL=PATH`
says. The first run is the reference (the paper's mode `off`) unless `--reference` names
another. Writes into --out:

- modes.md / modes.json: per run and approach, train and test success: the mean over seeds,
  the paper's 95% interval (`stats.ci95`, n = episodes of the split for one seed) and
  [min, max] over seeds. Paired against the reference run's DDPG-WCE (same placement, same
  seed index; "paired"), and each run's DDPG and DDPG-WCE against the reference's same
  approach ("paired_same": is the actor, or the search, better than the reference's?):
  the exact McNemar test (`stats.mcnemar_exact`), and the difference in success rate
  with a 95% normal (Wald) interval on the per-episode paired differences
  d = run - reference in {-1, 0, 1}, pooled over all seeds' episodes: mean(d) +- 1.96 sd(d)
  / sqrt(n). It measures placement-to-placement noise for these trained agents; the
  per-seed differences' [min, max] shows the seed spread.
- curves.csv / curves.png: the progress evaluations of metrics.jsonl (phase "eval":
  actor_success, wce_success on held-out placements of the training blocks): mean, min and
  max over seeds, one row per (run, iteration); two panels (actor alone, DDPG-WCE).
- timing.md / timing.json: the DDPG phase's wall-clock from the `wall_s` field (seconds since
  the phase (re)started, compile and progress evaluations included). A resume restarts it,
  so the log is split where wall_s goes down and the segments' last values are summed;
  lines a resume dropped (past its checkpoint) do not count. ms per iteration overall, and
  steady (without the chunks that compile, i.e. each segment's first, or that follow a
  progress evaluation); the progress evaluations' estimated time (one after a segment's
  last chunk, at the end or at a stop, is in no wall_s); ratios to the reference.

Pairing needs the same placements: every run's evaluation config (episodes, placement and
search seeds, search settings), env config (where config.json is found), seeds and block ids
must match, or the command stops before computing anything.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from wce_mjx import blocks, cli, figures, report, runs, stats
from wce_mjx.config import ConfigError

RUNS = runs.RUNS
PAIRED = ("DDPG-WCE", "DDPG")  # approaches of each run tested against the reference's WCE
EXECUTION_ONLY = ("search_chunk", "grasp_chunk")  # eval fields that do not change outcomes


class CompareError(ConfigError):
    pass


# ----------------------------------------------------------------------------- inputs


def load_run(label: str, results: Path, metrics: Path | None = None,
             table: str = "table1") -> dict[str, Any]:
    """One evaluated run: meta, outcomes, metrics.jsonl records, (if found) config.json, and
    the ids of each split of the object set it was evaluated on ({split: ids}, from the
    table's per-block rows)."""
    tj, npz = results / f"{table}.json", results / f"{table}_outcomes.npz"
    for f in (tj, npz):
        if not f.exists():
            raise CompareError(f"{label}: {f} not found (evaluate the run with this version of "
                               f"wce_mjx.evaluate, which writes {npz.name})")
    table = json.loads(tj.read_text())
    meta = table["meta"]
    split_ids: dict[str, list[int]] = {}
    for row in table["per_block"]:
        ids = split_ids.setdefault(row["split"], [])
        if row["block"] not in ids:
            ids.append(row["block"])
    if metrics is None:
        cands = [results / "metrics.jsonl", RUNS / meta["run"] / "metrics.jsonl"]
        metrics = next((c for c in cands if c.exists()), None)
        if metrics is None:
            raise CompareError(f"{label}: no metrics.jsonl (looked in {', '.join(map(str, cands))}"
                               f"); pass --metrics {label}=PATH")
    elif not metrics.exists():
        raise CompareError(f"{label}: {metrics} not found")
    recs = [json.loads(x) for x in metrics.read_text().splitlines() if x.strip()]
    cfg_path = metrics.parent / "config.json"
    config = json.loads(cfg_path.read_text()) if cfg_path.exists() else None
    return {"label": label, "results": str(results), "metrics": str(metrics), "meta": meta,
            "outcomes": report.load_outcomes(npz), "records": recs, "config": config,
            "split_ids": split_ids}


def check_pairable(runs: list[dict[str, Any]]) -> None:
    """Raise CompareError unless every run was evaluated on the same episodes."""
    def eval_cfg(r):
        return {k: v for k, v in r["meta"]["eval_config"].items() if k not in EXECUTION_ONLY}

    ref = runs[0]
    if "DDPG-WCE" not in ref["outcomes"]:
        raise CompareError(f"reference {ref['label']} has no DDPG-WCE outcomes")
    want = ref["outcomes"]["DDPG-WCE"].shape
    ref_env = _env(ref) if ref["config"] is not None else None
    for r in runs[1:]:
        a, b = eval_cfg(ref), eval_cfg(r)
        diff = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
        if diff:
            raise CompareError(
                f"{r['label']} was evaluated with another config than {ref['label']} "
                f"({', '.join(f'{k}: {a.get(k)} vs {b.get(k)}' for k in diff)}): its episodes "
                f"do not pair up; re-evaluate with the same wce_mjx.evaluate flags")
        if ref_env is not None and r["config"] is not None and ref_env != _env(r):
            raise CompareError(f"{r['label']} and {ref['label']} were evaluated in different env "
                               f"configs (config.json 'env', with the object set evaluated on): "
                               f"the placements differ")
        ia, ib = ref["outcomes"]["_block_ids"], r["outcomes"]["_block_ids"]
        if ia.shape != ib.shape or not np.array_equal(ia, ib):
            raise CompareError(f"{r['label']}: block ids of the episodes differ from "
                               f"{ref['label']}'s ({len(ib)} vs {len(ia)} episodes)")
        for name in PAIRED:
            if name in r["outcomes"] and r["outcomes"][name].shape != want:
                raise CompareError(f"{r['label']} {name}: outcomes of shape "
                                   f"{r['outcomes'][name].shape} (seeds, episodes), the "
                                   f"reference's "
                                   f"DDPG-WCE {want}: seeds pair by index, so they must match")


# ----------------------------------------------------------------------------- statistics


def rates(outcomes: np.ndarray, mask: np.ndarray) -> dict[str, Any]:
    """Mean over seeds, the paper's interval and the seed spread of outcomes [S, E][:, mask]."""
    per_seed = outcomes[:, mask].mean(axis=1)
    p = float(per_seed.mean())
    return {"seed_mean": p, "ci95": stats.ci95(p, int(mask.sum())),
            "seed_min": float(per_seed.min()), "seed_max": float(per_seed.max()),
            "per_seed": [float(x) for x in per_seed]}


def paired(run: np.ndarray, ref: np.ndarray) -> dict[str, Any]:
    """Run vs reference outcomes [S, n] (same placements): McNemar and the rate difference."""
    t = stats.mcnemar_exact(run, ref)
    d = np.asarray(run, float) - np.asarray(ref, float)
    n = d.size
    mean = float(d.mean())
    half = 1.96 * float(d.std(ddof=1)) / math.sqrt(n) if n > 1 else 0.0
    per_seed = d.mean(axis=1)
    return {"run_only": t["a_only"], "ref_only": t["b_only"], "discordant": t["discordant"],
            "p_value": t["p_value"], "episodes": n, "diff": mean,
            "diff_ci95": [mean - half, mean + half],
            "diff_seed_min": float(per_seed.min()), "diff_seed_max": float(per_seed.max())}


def modes(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The modes.json content; runs[0] is the reference."""
    ref = runs[0]
    ids = ref["outcomes"]["_block_ids"]
    out: dict[str, Any] = {"reference": ref["label"],
                           "paired_against": f"{ref['label']} DDPG-WCE",
                           "eval_config": ref["meta"]["eval_config"], "runs": {},
                           "paired": {"train": {}, "test": {}},
                           "paired_same": {"train": {}, "test": {}}}
    for r in runs:
        names = [k for k in r["outcomes"] if not k.startswith("_")]
        out["runs"][r["label"]] = {
            "results": r["results"], "run": r["meta"].get("run"),
            "seeds": r["meta"].get("seeds"), "trained": r["meta"].get("trained", {}),
            "search_in_training": _train_field(r, "search_in_training"),
            "distill_weight": _train_field(r, "distill_weight"),
            "splits": {s: {a: rates(r["outcomes"][a], _mask(ref, ids, s))
                           for a in names} for s in ("train", "test")}}
        for split in ("train", "test"):
            m = _mask(ref, ids, split)
            base = ref["outcomes"]["DDPG-WCE"][:, m]
            out["paired"][split][r["label"]] = {
                a: paired(r["outcomes"][a][:, m], base) for a in PAIRED
                if a in r["outcomes"] and not (r is ref and a == "DDPG-WCE")}
            if r is not ref:
                out["paired_same"][split][r["label"]] = {
                    a: paired(r["outcomes"][a][:, m], ref["outcomes"][a][:, m])
                    for a in PAIRED if a in r["outcomes"] and a in ref["outcomes"]}
    return out


def _mask(run: dict[str, Any], block_ids: np.ndarray, split: str) -> np.ndarray:
    """Which episodes of block_ids [E] are objects of `split` in `run`'s evaluation."""
    return np.isin(block_ids, run["split_ids"].get(split, []))


def _env(run: dict[str, Any]) -> Any:
    """The EnvConfig of the run's evaluation: its config.json's, fields it predates at their
    defaults (as the run was trained: `runs.load_config`), with the object set the evaluation
    ran on (its meta's "objects", where not the run's own: e.g. `--blocks assets/blocks.json`
    for a run trained on assets/polycubes.json) as the file it resolves to."""
    env = runs.load_config(Path(run["metrics"]).parent).env
    objects = run["meta"].get("objects", {}).get("set", env.objects)
    return dataclasses.replace(env, objects=str(blocks.resolve(objects)))


def _train_field(run: dict[str, Any], key: str) -> Any:
    return (run["config"] or {}).get("ddpg", {}).get(key)


def modes_markdown(m: dict[str, Any]) -> str:
    lines = ["# Search inside training: success per mode", "",
             f"Evaluation: {m['eval_config']['episodes']} episodes per block per seed, "
             f"placement seed {m['eval_config']['placement_seed']}, the same placements for "
             f"every run. Success: mean over seeds +- the paper's 95% interval "
             f"1.96 sqrt(p(1-p)/n) (n = episodes of the split for one seed); [min, max] over "
             f"seeds.", ""]
    for label, r in m["runs"].items():
        note = report.unfinished_note({"trained": r["trained"]})
        if note:
            lines += [f"{label}: {note[0]}", ""]
    lines += ["| Run | Mode | Approach | Seeds | Train | Test |", "|---|---|---|---|---|---|"]
    for label, r in m["runs"].items():
        mode = r["search_in_training"] or "?"
        if r["distill_weight"] is not None and mode in ("distill", "both"):
            mode += f" (w = {r['distill_weight']:g})"
        for a, tr in r["splits"]["train"].items():
            te = r["splits"]["test"][a]
            cells = [f"{pct(x['seed_mean'])} +- {pct(x['ci95'])}% "
                     f"[{100 * x['seed_min']:.1f}, {100 * x['seed_max']:.1f}]" for x in (tr, te)]
            lines.append(f"| {label} | {mode} | {a} | {len(tr['per_seed'])} | {cells[0]} | "
                         f"{cells[1]} |")
    for split, title in (("train", "training blocks"), ("test", "test blocks")):
        if not m.get("paired_same", {}).get(split):
            continue
        lines += ["", f"## Paired against {m['reference']}'s same approach, {title}", "",
                  "Each run's DDPG against the reference's DDPG, its DDPG-WCE against the "
                  "reference's DDPG-WCE (same placement, same seed index); columns as below.",
                  "", "| Run | Approach | Run only | Reference only | p | Difference (pp) |",
                  "|---|---|---|---|---|---|"]
        lines += _paired_rows(m["paired_same"][split])
    for split, title in (("test", "test blocks"), ("train", "training blocks")):
        lines += ["", f"## Paired against {m['paired_against']}, {title}", "",
                  "Exact McNemar test on the discordant episode pairs (same placement, same seed "
                  "index); difference = run - reference in percentage points, 95% normal "
                  "interval on the per-episode differences pooled over seeds; [min, max] of "
                  "the per-seed differences.", "",
                  "| Run | Approach | Run only | Reference only | p | Difference (pp) |",
                  "|---|---|---|---|---|---|"]
        lines += _paired_rows(m["paired"][split])
    return "\n".join(lines) + "\n"


def pct(x: float) -> str:
    """A rate or difference in percent (points), 2 decimals."""
    return f"{100 * x:.2f}"


def _paired_rows(tests: dict[str, dict[str, dict[str, Any]]]) -> list[str]:
    """Table rows of paired tests {run: {approach: paired(...)}}."""
    out = []
    for label, per in tests.items():
        for a, t in per.items():
            lo, hi = t["diff_ci95"]
            out.append(f"| {label} | {a} | {t['run_only']} | {t['ref_only']} | "
                       f"{t['p_value']:.3g} | {pct(t['diff'])} [{pct(lo)}, {pct(hi)}] "
                       f"(seeds {pct(t['diff_seed_min'])} to {pct(t['diff_seed_max'])}) |")
    return out


# ----------------------------------------------------------------------------- curves


CURVE_KEYS = (("actor_success", "DDPG (actor alone)"), ("wce_success", "DDPG-WCE"))


def curve_rows(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (run, iteration) of the progress evaluations: mean/min/max over seeds."""
    rows = []
    for r in runs:
        by_it: dict[int, list[dict[str, Any]]] = {}
        for rec in r["records"]:
            if rec["phase"] == "eval":
                by_it.setdefault(int(rec["iteration"]), []).append(rec)
        for it in sorted(by_it):
            row: dict[str, Any] = {"mode": r["label"], "iteration": it, "seeds": len(by_it[it])}
            for key, _ in CURVE_KEYS:
                v = np.array([rec[key] for rec in by_it[it]], float)
                row.update({f"{key}_mean": float(v.mean()), f"{key}_min": float(v.min()),
                            f"{key}_max": float(v.max())})
            rows.append(row)
    return rows


def write_curves(rows: list[dict[str, Any]], out: Path) -> None:
    """curves.csv and curves.png (two panels: the actor alone, DDPG-WCE)."""
    fields = ["mode", "iteration", "seeds"] + [f"{k}_{s}" for k, _ in CURVE_KEYS
                                               for s in ("mean", "min", "max")]
    with (out / "curves.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)
    plt = figures.pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    for ax, (key, title) in zip(axes, CURVE_KEYS, strict=True):
        for mode in dict.fromkeys(r["mode"] for r in rows):
            pts = [r for r in rows if r["mode"] == mode]
            x = [r["iteration"] for r in pts]
            (line,) = ax.plot(x, [r[f"{key}_mean"] for r in pts], lw=1.5, label=mode)
            ax.fill_between(x, [r[f"{key}_min"] for r in pts], [r[f"{key}_max"] for r in pts],
                            color=line.get_color(), alpha=0.2, lw=0)
        ax.set_title(f"{title}: held-out placements of training blocks", fontsize=9)
        ax.set_xlabel("iteration")
        ax.set_ylim(-0.02, 1.02)
    axes[0].set_ylabel("success (mean over seeds; band: min-max)")
    if rows:
        axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "curves.png", dpi=110)
    plt.close(fig)


# ----------------------------------------------------------------------------- timing


def ddpg_timing(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Wall-clock of the DDPG phase from its metrics.jsonl records (see the module docstring).

    Steady: the chunks that neither start a segment (compile) nor follow a progress
    evaluation (which runs between two chunks and lands in the next one's wall_s, its first
    call compiling the evaluator); eval_s: the estimated time of those evaluations."""
    lines = [r for r in records if r["phase"] == "ddpg" and "wall_s" in r]
    if not lines:
        return {"iterations": 0, "segments": 0, "wall_s": 0.0, "ms_per_iteration": None,
                "steady_ms_per_iteration": None, "eval_s": None}
    first_seed = min(r["seed"] for r in lines)  # every seed of a chunk has the same wall_s
    lines = [r for r in lines if r["seed"] == first_seed]
    evals = {int(r["iteration"]) for r in records if r["phase"] == "eval"}
    segments: list[list[dict[str, Any]]] = [[lines[0]]]
    for r in lines[1:]:
        if r["wall_s"] < segments[-1][-1]["wall_s"]:  # the phase (re)started: a resume
            segments.append([])
        segments[-1].append(r)
    wall = sum(s[-1]["wall_s"] for s in segments)
    iters = int(lines[-1]["iteration"])
    steady = [0.0, 0]  # seconds, iterations
    after_eval = []  # (seconds, iterations) of chunks that follow a progress evaluation
    for seg in segments:
        for prev, cur in zip(seg, seg[1:], strict=False):
            dt, dit = cur["wall_s"] - prev["wall_s"], int(cur["iteration"]) - int(prev["iteration"])
            if int(prev["iteration"]) in evals:
                after_eval.append((dt, dit))
            else:
                steady[0] += dt
                steady[1] += dit
    ms = 1000 * steady[0] / steady[1] if steady[1] else None
    eval_s = sum(dt - dit * ms / 1000 for dt, dit in after_eval) if ms is not None else None
    return {"iterations": iters, "segments": len(segments), "wall_s": float(wall),
            "ms_per_iteration": 1000 * wall / iters if iters else None,
            "steady_ms_per_iteration": ms, "eval_s": eval_s}


def _cards(run: dict[str, Any]) -> list[str]:
    """Cards recorded for the run's training stage in provenance.json (the scripts' stamps)."""
    res = Path(run["results"])
    cards = []
    for p in (res / "provenance.json", res.parent / "provenance.json"):
        if p.exists():
            stages = json.loads(p.read_text()).get("stages", {})
            for name in ("train", f"train-{run['label']}"):
                if name in stages and stages[name].get("card"):
                    cards.append(stages[name]["card"])
    return sorted(set(cards))


def timing(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """timing.json content: per run, the DDPG wall-clock and ratios to runs[0]."""
    out: dict[str, Any] = {"reference": runs[0]["label"], "runs": {}}
    ref = ddpg_timing(runs[0]["records"])
    for r in runs:
        t = ddpg_timing(r["records"])
        for k in ("ms_per_iteration", "steady_ms_per_iteration"):
            t[f"{k}_ratio"] = (t[k] / ref[k]) if t[k] and ref[k] else None
        cfg = r["config"] or {}
        t.update(cards=_cards(r), seeds=cfg.get("seeds"), eval_every=cfg.get("eval_every"),
                 eval_episodes=cfg.get("eval_episodes"))
        out["runs"][r["label"]] = t
    return out


def timing_markdown(t: dict[str, Any]) -> str:
    def f(x, fmt):
        return "-" if x is None else format(x, fmt)

    lines = ["# Search inside training: DDPG training wall-clock", "",
             "From metrics.jsonl `wall_s` (seconds since the DDPG phase (re)started, compile and "
             "progress evaluations included; resumed segments summed). Steady: without the "
             "chunks that compile (each segment's first) or follow a progress evaluation; "
             "Eval: the progress evaluations' estimated seconds (their compile included). "
             f"Ratio: to {t['reference']}. Compare only runs with the same card, seeds and "
             "progress-evaluation settings.", "",
             "| Run | Card | Seeds | Eval every / episodes | Iterations | Segments | Wall (s) | "
             "ms / it | Ratio | Steady ms / it | Ratio | Eval (s) |", "|---" * 12 + "|"]
    for label, r in t["runs"].items():
        lines.append(f"| {label} | {', '.join(r['cards']) or '?'} | {f(r['seeds'], '')} | "
                     f"{f(r['eval_every'], '')} / {f(r['eval_episodes'], '')} | "
                     f"{r['iterations']} | {r['segments']} | {r['wall_s']:.1f} | "
                     f"{f(r['ms_per_iteration'], '.2f')} | "
                     f"{f(r['ms_per_iteration_ratio'], '.2f')} | "
                     f"{f(r['steady_ms_per_iteration'], '.2f')} | "
                     f"{f(r['steady_ms_per_iteration_ratio'], '.2f')} | "
                     f"{f(r['eval_s'], '.1f')} |")
    keys = {(r["seeds"], r["eval_every"], r["eval_episodes"]) for r in t["runs"].values()}
    cards = {tuple(r["cards"]) for r in t["runs"].values() if r["cards"]}
    if len(keys) > 1 or len(cards) > 1:
        lines += ["", "**Warning**: the runs differ in card, seeds or progress-evaluation "
                      "settings; the ratios mix those differences in."]
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- sweep


def final_progress(records: list[dict[str, Any]]) -> dict[str, Any]:
    """The last progress evaluation of a run: iteration and mean over seeds of each success."""
    evals = [r for r in records if r["phase"] == "eval"]
    if not evals:
        raise CompareError("no progress evaluations (phase 'eval') in metrics.jsonl: train "
                           "with --eval_every")
    it = max(int(r["iteration"]) for r in evals)
    last = [r for r in evals if int(r["iteration"]) == it]
    return {"iteration": it, **{k: float(np.mean([r[k] for r in last])) for k, _ in CURVE_KEYS}}


def sweep_choice(candidates: dict[str, Path]) -> dict[str, Any]:
    """{weight: metrics.jsonl} -> the weight with the best final progress `wce_success`
    (held-out placements of the TRAINING blocks; never test blocks). Ties: the first given."""
    scores = {w: final_progress([json.loads(x) for x in Path(p).read_text().splitlines()
                                 if x.strip()]) for w, p in candidates.items()}
    best = max(scores, key=lambda w: scores[w]["wce_success"])  # max keeps the first of ties
    return {"distill_weight": float(best), "criterion": "final progress wce_success (held-out "
            "placements of the training blocks)", "candidates": scores}


# ----------------------------------------------------------------------------- main


def _pairs(items: list[str], what: str) -> list[tuple[str, Path]]:
    out = []
    for s in items:
        label, sep, path = s.partition("=")
        if not sep:
            label, path = Path(s).name, s
        if not label or not path:
            raise CompareError(f"{what}: expected LABEL=PATH, got {s!r}")
        out.append((label, Path(path)))
    return out


def main(argv: list[str] | None = None) -> int:
    cmd = cli.Command(
        prog="python -m wce_mjx.lab.compare",
        description="Compare evaluated runs (e.g. the search_in_training modes) against a "
                    "reference run on the same evaluation episodes: success per run and "
                    "approach with paired McNemar tests and rate differences against the "
                    "reference's DDPG-WCE (modes.md/json), progress curves (curves.csv/png) "
                    "and DDPG training wall-clock (timing.md/json).",
        epilog="Differences carry a 95% normal interval on the per-episode paired "
               "differences, pooled over seeds. Stops (status 2) before writing anything if "
               "the runs' evaluation configs, env configs, seed counts or block ids differ.")
    cmd.add("runs", nargs="+", metavar="LABEL=RESULTS_DIR",
            help="results folder of an evaluated run (table1.json and "
                 "table1_outcomes.npz from wce_mjx.evaluate); LABEL defaults to the "
                 "folder name. metrics.jsonl is read from RESULTS_DIR, else from "
                 "experiments/runs/<run>/")
    cmd.add("--reference", default=None,
            help="label of the reference run (default: the first)")
    cmd.add("--metrics", action="append", default=[], metavar="LABEL=PATH",
            help="metrics.jsonl of run LABEL (repeatable); config.json beside it "
                 "is read too")
    cmd.add("--table", default="table1",
            help="evaluation file stem (default table1: table1.json, "
                 "table1_outcomes.npz)")
    cmd.add("--out", required=True, help="output folder")
    return cmd.run(_main, argv)


def _main(args: Any) -> int:
    specs = _pairs(args.runs, "runs")
    metrics = dict(_pairs(args.metrics, "--metrics"))
    labels = [lab for lab, _ in specs]
    if len(set(labels)) != len(labels):
        raise CompareError(f"run labels must be unique, got {labels}")
    unknown = set(metrics) - set(labels)
    if unknown:
        raise CompareError(f"--metrics: unknown label(s) {sorted(unknown)}; runs: {labels}")
    ref = args.reference or labels[0]
    if ref not in labels:
        raise CompareError(f"--reference {ref!r} is not one of {labels}")
    specs.sort(key=lambda s: s[0] != ref)  # the reference first, the rest in order
    runs = [load_run(lab, p, metrics.get(lab), args.table) for lab, p in specs]
    check_pairable(runs)
    m = modes(runs)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "modes.json").write_text(json.dumps(m, indent=2))
    (out / "modes.md").write_text(modes_markdown(m))
    write_curves(curve_rows(runs), out)
    t = timing(runs)
    (out / "timing.json").write_text(json.dumps(t, indent=2))
    (out / "timing.md").write_text(timing_markdown(t))
    print(modes_markdown(m))
    print(timing_markdown(t))
    print(f"wrote {out}/modes.md, modes.json, curves.csv, curves.png, timing.md, timing.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
