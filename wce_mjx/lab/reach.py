"""`python -m wce_mjx.lab.reach`: success by the block's distance from the workspace centre.

CE (the critic alone, Table I) starts its search at the middle of the action box with the
paper's sigma^2 = 0.09 per action coordinate, i.e. sigma = 0.3 * 15 cm = 4.5 cm in x and y,
while blocks lie uniformly in the 30 x 30 cm workspace. This tool measures whether that
start explains CE's success: every episode of an evaluation is binned by the block's
distance from the workspace centre, d = max(|x|, |y|) of its COM (the square workspace's
own distance: a block at d lies on the border of the square of half side d; the search's
sigma is per axis), and each approach's success is reported per bin and split.

Inputs
    --results DIR   an evaluation of `wce_mjx.evaluate` (table1.json, table1_outcomes.npz).
                    Its placements are rebuilt with `wce_mjx.evaluator.make_episodes` from the
                    evaluation's own EvalConfig (table1.json meta) and the run's env config
                    (DIR/config.json, else experiments/runs/<run>/config.json); the rebuilt
                    block ids must equal the outcomes' `_block_ids`, else it stops. No model
                    is needed for this part.
    --run RUN       (optional) the trained run of that evaluation; adds rows evaluated here,
                    on the same placements, for every seed of the run:
                    - "CE (recomputed)": the paper's CE again; its agreement with the
                      evaluation's CE episodes is reported (same machine: all of them);
                    - "CE, workspace-wide init (sigma^2 = v)": CE with search.init_var = v
                      for each v of --wide-var (default 1/3, the variance of a uniform
                      distribution over [-1, 1]: a start that covers the whole action box);
                    - "critic's best of K uniform": per state, the critic's argmax over a
                      fixed set of K uniform random actions (key --seed, one per state; a
                      smaller K of --argmax-k is a prefix of the same set). As K grows this is
                      the grasp a perfect maximiser of this critic would choose: an upper
                      bound, up to sampling, on what any search over the critic can reach.

Writes into --out: reach.json (per row, split and bin: episodes, successes, rate, Wilson 95%
interval), reach.md, reach.png (success against distance, one panel per split) and, with
--run, reach_outcomes.npz (the new rows' episodes, `wce_mjx.report.save_outcomes` format).
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from wce_mjx import cli, evaluate, evaluator, figures, report, runs, stats
from wce_mjx.config import ConfigError, EvalConfig
from wce_mjx.env import GraspEnv

EDGES_CM = (0.0, 3.0, 6.0, 9.0, 12.0, 15.0)  # default bin edges of d, cm
WIDE_VAR = 1.0 / 3.0  # variance of U[-1, 1]: a CE start that covers the action box
ARGMAX_K = (256, 1024)
WIDE_LABEL = "CE, workspace-wide init (sigma^2 = {v:.3g})"
ARGMAX_LABEL = "critic's best of {k} uniform"
RECOMPUTED = "CE (recomputed)"


class ReachError(ConfigError):
    pass


# ----------------------------------------------------------------------------- statistics


def block_distance(xy: np.ndarray) -> np.ndarray:
    """d = max(|x|, |y|) (m) of block COM positions xy [E, 2] (m)."""
    xy = np.asarray(xy, np.float64)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise ReachError(f"xy: expected shape [E, 2], got {xy.shape}")
    return np.max(np.abs(xy), axis=1)


def wilson(successes: int, n: int) -> tuple[float, float]:
    """Wilson score 95% interval of a binomial rate (nan, nan for n = 0)."""
    if n == 0:
        return float("nan"), float("nan")
    z, p = 1.959964, successes / n
    mid = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, mid - half), min(1.0, mid + half)


def check_edges(edges: tuple[float, ...], name: str = "edges") -> None:
    """ReachError unless edges start at 0 and strictly increase (at least one bin)."""
    steps = np.diff(np.asarray(edges, np.float64))
    if len(edges) < 2 or edges[0] != 0 or np.any(steps <= 0):
        raise ReachError(f"{name}: must start at 0 and strictly increase, got {list(edges)}")


def bin_rates(dist: np.ndarray, outcomes: np.ndarray, mask: np.ndarray,
              edges: tuple[float, ...]) -> dict[str, Any]:
    """Success of outcomes [S, E] (0/1, all seeds pooled) over the episodes of `mask` [E],
    overall and per bin [lo, hi) of dist [E] (m; the last bin includes its upper edge, and
    a distance beyond it falls in no bin)."""
    check_edges(edges)
    outcomes = np.atleast_2d(np.asarray(outcomes, np.float64))
    if outcomes.shape[1] != len(dist) or len(mask) != len(dist):
        raise ReachError(f"outcomes {outcomes.shape}, dist {len(dist)} and mask {len(mask)} "
                         f"disagree on the number of episodes")

    def cell(m: np.ndarray) -> dict[str, Any]:
        r = outcomes[:, m]
        n, k = int(r.size), int(r.sum())
        lo, hi = wilson(k, n)
        return {"episodes": n, "successes": k, "rate": k / n if n else float("nan"),
                "wilson95": [lo, hi]}

    bins = []
    for i, (lo, hi) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
        last = i == len(edges) - 2
        m = mask & (dist >= lo) & ((dist <= hi) if last else (dist < hi))
        bins.append({"lo_m": float(lo), "hi_m": float(hi), **cell(m)})
    return {"all": cell(mask), "bins": bins}


def summarise(rows: dict[str, np.ndarray], dist: np.ndarray, block_ids: np.ndarray,
              objects: Any, edges: tuple[float, ...]) -> dict[str, Any]:
    """{row label: outcomes [S, E]} -> {label: {split: bin_rates}} for the set's splits."""
    out: dict[str, Any] = {}
    for label, r in rows.items():
        out[label] = {s: bin_rates(dist, r, stats.split_mask(block_ids, s, objects), edges)
                      for s in objects.splits
                      if stats.split_mask(block_ids, s, objects).any()}
    return out


# ----------------------------------------------------------------------------- placements


def evaluation_of(results: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """(table1.json meta, outcomes) of an evaluation folder."""
    tj, npz = results / "table1.json", results / "table1_outcomes.npz"
    for f in (tj, npz):
        if not f.exists():
            raise ReachError(f"--results: {f} not found (an evaluation of wce_mjx.evaluate)")
    return json.loads(tj.read_text())["meta"], report.load_outcomes(npz)


def env_config_dir(results: Path, meta: dict[str, Any]) -> Path:
    """The folder whose config.json holds the evaluated run's env config."""
    for cand in (results, runs.RUNS / str(meta.get("run", ""))):
        if (cand / "config.json").exists():
            return cand
    raise ReachError(f"--results: no config.json in {results} or in the run folder "
                     f"{runs.RUNS / str(meta.get('run', ''))}: the env (camera, object set) "
                     f"of the evaluation is unknown")


def placements(results: Path) -> tuple[GraspEnv, EvalConfig, evaluator.Episodes,
                                       dict[str, np.ndarray]]:
    """The env, EvalConfig and episodes (placements and observations) of an evaluation,
    rebuilt with make_episodes, and its outcomes; ReachError if the block ids differ."""
    meta, outcomes = evaluation_of(results)
    cfg = cli.from_dict(EvalConfig, meta["eval_config"])
    env = GraspEnv(runs.load_config(env_config_dir(results, meta)).env)
    episodes = evaluator.make_episodes(env, cfg)
    want = outcomes["_block_ids"]
    if episodes.block_ids.shape != want.shape or not np.array_equal(episodes.block_ids, want):
        raise ReachError(f"--results: the rebuilt placements' block ids ({len(episodes.block_ids)}"
                         f" episodes) differ from the evaluation's ({len(want)}): another "
                         f"object set or episode count")
    return env, cfg, episodes, outcomes


# ----------------------------------------------------------------------------- new rows


def critic_q(nets: Any, critic: Any, obs: jax.Array, actions: jax.Array) -> jax.Array:
    """Q [B, K] of one seed's critic at actions [B, K, d] of states obs [B, ...] (the trunk
    once per state, the head per action, as the search evaluates it)."""
    return nets.q_per_state(critic, obs, actions)


def uniform_actions(key: jax.Array, states: int, k: int, dim: int = 3) -> jax.Array:
    """A fixed set of k uniform actions in [-1, 1]^dim per state, [states, k, dim]: state i's
    from key i of split(key, states), so the set of k' < k is its prefix."""
    keys = jax.random.split(key, states)
    return jax.vmap(lambda kk: jax.random.uniform(kk, (k, dim), minval=-1.0, maxval=1.0))(keys)


def best_of_uniform(nets: Any, critic: Any, obs: jax.Array, key: jax.Array,
                    ks: tuple[int, ...], chunk: int = 16) -> dict[int, jax.Array]:
    """{k: actions [B, d]}: per state, the critic's argmax over the first k of a fixed set of
    max(ks) uniform actions (`uniform_actions`), states evaluated `chunk` at a time."""
    kmax = max(ks)
    actions = uniform_actions(key, obs.shape[0], kmax, nets.action_dim)
    q_fn = jax.jit(lambda o, a: critic_q(nets, critic, o, a))
    q = evaluator.chunked(q_fn, obs.shape[0], chunk, obs, actions)  # [B, kmax]
    rows = jnp.arange(obs.shape[0])
    return {k: actions[rows, jnp.argmax(q[:, :k], axis=1)] for k in ks}


def new_rows(env: GraspEnv, cfg: EvalConfig, episodes: evaluator.Episodes, params: dict[str, Any],
             nets: Any, wide_vars: tuple[float, ...], ks: tuple[int, ...], key: jax.Array
             ) -> dict[str, np.ndarray]:
    """Outcomes [S, E] of the rows evaluated here (module docstring), on `episodes`."""
    ev = evaluator.Evaluator(env, nets, params, cfg)
    out = {RECOMPUTED: ev.outcomes(ev.actions("CE", episodes), episodes)}
    for v in wide_vars:
        wcfg = dataclasses.replace(cfg, search=dataclasses.replace(cfg.search, init_var=v))
        wev = evaluator.Evaluator(env, nets, params, wcfg)
        out[WIDE_LABEL.format(v=v)] = wev.outcomes(wev.actions("CE", episodes), episodes)
    seeds = jax.tree_util.tree_leaves(params["critic"])[0].shape[0]
    best = [best_of_uniform(nets, evaluator.seed_params(params["critic"], s), episodes.obs,
                            key, ks) for s in range(seeds)]
    for k in ks:
        acts = jnp.stack([b[k] for b in best])  # [S, E, 3]
        out[ARGMAX_LABEL.format(k=k)] = ev.outcomes(acts, episodes)
    return out


# ----------------------------------------------------------------------------- report


def markdown(rep: dict[str, Any]) -> str:
    m = rep["meta"]
    edges = m["edges_m"]
    head = [f"{100 * a:.0f}-{100 * b:.0f} cm" for a, b in zip(edges[:-1], edges[1:], strict=True)]
    lines = [f"# Success by the block's distance from the workspace centre ({m['results']})",
             "", f"d = max(|x|, |y|) of the block's COM on the evaluation's placements "
             f"({m['episodes_per_block']} per block, placement seed {m['placement_seed']}; "
             f"the evaluation's rows (table1_outcomes.npz) ran on {m['evaluated_on']}"
             + (f", the rows evaluated here on {m.get('card', '?')}" if "run_dir" in m else "")
             + f"). CE's initial sigma is {100 * m['ce_init_sigma_m']:.1f} cm in x and y. "
             "Cell: success % (episodes); all seeds pooled.", ""]
    if "ce_recomputed_agreement" in m:
        a = m["ce_recomputed_agreement"]
        lines += [f"CE recomputed here agrees with the evaluation's CE on {a['same']} of "
                  f"{a['episodes']} episodes.", ""]
    for split in next(iter(rep["rows"].values())):
        lines += [f"## {split} blocks", "", "| row | all | " + " | ".join(head) + " |",
                  "|---" * (len(head) + 2) + "|"]
        for label, per in rep["rows"].items():
            r = per[split]
            cells = [f"{100 * r['all']['rate']:.1f}% ({r['all']['episodes']})"]
            cells += [f"{100 * b['rate']:.1f}% ({b['episodes']})" if b["episodes"] else "-"
                      for b in r["bins"]]
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def plot(rep: dict[str, Any], path: Path) -> None:

    plt = figures.pyplot()
    splits = list(next(iter(rep["rows"].values())))
    fig, axes = plt.subplots(1, len(splits), figsize=(5 * len(splits), 3.8), sharey=True,
                             squeeze=False)
    sigma = rep["meta"]["ce_init_sigma_m"]
    for ax, split in zip(axes[0], splits, strict=True):
        for label, per in rep["rows"].items():
            if label == RECOMPUTED:  # a check of the placements, drawn over CE's own line
                continue
            bins = [b for b in per[split]["bins"] if b["episodes"]]
            x = [50 * (b["lo_m"] + b["hi_m"]) for b in bins]
            y = np.array([b["rate"] for b in bins])
            err = np.array([[b["rate"] - b["wilson95"][0] for b in bins],
                            [b["wilson95"][1] - b["rate"] for b in bins]])
            ax.errorbar(x, y, yerr=err, marker="o", ms=3, lw=1.2, capsize=2, label=label)
        for k in (1, 2, 3):
            if k * sigma <= rep["meta"]["edges_m"][-1]:
                ax.axvline(100 * k * sigma, color="0.6", lw=0.8, ls=":")
        ax.set_title(f"{split} blocks ({rep['meta']['results']}); dotted: CE's initial "
                     f"1-3 sigma", fontsize=9)
        ax.set_xlabel("block COM's max(|x|, |y|) (cm)")
        ax.set_ylim(-0.02, 1.02)
    axes[0][0].set_ylabel("success (Wilson 95%)")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _floats(text: str, name: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise ReachError(f"{name}: expected comma-separated numbers, got {text!r}") from None


def main(argv: list[str] | None = None) -> int:
    cmd = cli.Command(
        prog="python -m wce_mjx.lab.reach",
        description="Success of each approach of an evaluation by the block's distance from "
                    "the workspace centre (max(|x|, |y|) of its COM), per split; with --run, "
                    "also CE from a workspace-wide start and the critic's best of K uniform "
                    "random grasps, on the same placements. Writes reach.{json,md,png}.")
    cmd.add("--results", required=True,
                        help="evaluation folder (table1.json, table1_outcomes.npz)")
    cmd.add_run(default="", help="the evaluated run(s): adds the rows evaluated here "
                                 "(default: none)")
    cmd.add("--edges", default=",".join(f"{e:g}" for e in EDGES_CM),
                        help="bin edges of the distance, cm, from 0 (default %(default)s)")
    cmd.add("--wide-var", default=f"{WIDE_VAR:.6g}",
                        help="comma-separated initial sigma^2 of the workspace-wide CE rows "
                             "(action units; default 1/3; '' = none)")
    cmd.add("--argmax-k", default=",".join(map(str, ARGMAX_K)),
                        help="comma-separated K of the critic's best-of-K-uniform rows "
                             "(default %(default)s; '' = none)")
    cmd.add("--seed", type=int, default=0, help="key of the uniform actions")
    cmd.add("--out", required=True, help="output folder")
    return cmd.run(_main, argv, failures=())


def _main(args: Any) -> int:
    edges_cm = _floats(args.edges, "--edges")
    check_edges(edges_cm, "--edges (cm)")
    edges = tuple(e / 100 for e in edges_cm)
    wide = _floats(args.wide_var, "--wide-var")
    if any(not (v > 0 and math.isfinite(v)) for v in wide):
        raise ReachError(f"--wide-var: every variance must be > 0, got {list(wide)}")
    ks = tuple(int(k) for k in _floats(args.argmax_k, "--argmax-k"))
    if any(k < 1 for k in ks):
        raise ReachError(f"--argmax-k: every K must be >= 1, got {list(ks)}")
    results = Path(args.results)
    meta, _ = evaluation_of(results)
    loaded = evaluate.load(args.run) if args.run else None
    t0 = time.time()
    env, cfg, episodes, outcomes = placements(results)
    rows = {k: v for k, v in outcomes.items() if not k.startswith("_")}
    report_meta: dict[str, Any] = {
        "results": results.name, "run": meta.get("run"), "evaluated_on": meta.get("card", "?"),
        "episodes_per_block": cfg.episodes, "placement_seed": cfg.placement_seed,
        "distance": "max(|x|, |y|) of the block's COM, m", "edges_m": list(edges),
        "ce_init_sigma_m": math.sqrt(cfg.search.init_var) * env.config.workspace_half}
    if loaded is not None:
        _, nets, params, run_dirs = loaded
        if params["config"].env != env.config:
            raise ConfigError(f"--run {args.run}: its env config differs from the "
                              f"evaluation's")
        extra = new_rows(env, cfg, episodes, params, nets, wide, ks, jax.random.PRNGKey(args.seed))
        if "CE" in rows and rows["CE"].shape == extra[RECOMPUTED].shape:
            same = int(np.sum(rows["CE"] == extra[RECOMPUTED]))
            report_meta["ce_recomputed_agreement"] = {"same": same,
                                                      "episodes": int(rows["CE"].size)}
        rows.update(extra)
        report_meta.update(argmax_k=list(ks), wide_var=list(wide), uniform_seed=args.seed,
                           run_dir=runs.runs_name(run_dirs))
    dist = block_distance(np.asarray(episodes.states.pose)[:, :2])
    rep = {"meta": {**report_meta, **runs.provenance(), "wall_s": time.time() - t0},
              "rows": summarise(rows, dist, episodes.block_ids, env.objects, edges)}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "reach.json").write_text(json.dumps(rep, indent=1))
    (out / "reach.md").write_text(markdown(rep))
    plot(rep, out / "reach.png")
    if loaded is not None:
        report.save_outcomes(out / "reach_outcomes.npz",
                           {**{k: v for k, v in rows.items() if k not in outcomes},
                            "_block_ids": episodes.block_ids})
    print(markdown(rep))
    print(f"wrote {out}/reach.json, reach.md, reach.png ({time.time() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
