"""The CPU learning check: does DDPG learn to grasp at the paper's workspace? (no GPU needed)

Each arm is the paper's experiment scaled down to 2 CPU cores (about 7 minutes of training;
the `cpu` preset of `python -m wce_mjx.train`):
the 30 x 30 cm workspace, 32 x 32 RGB-D images at a 24 degree field of view (the workspace
fills the image as at 128 px and 40 degrees), batch 32, replay 1,024 prefilled with 512,
32 worlds, eps / sigma / beta schedules over 1,280 iterations, 3,200 iterations. It runs the
project's own commands:

  python -m wce_mjx.train     (the arm's flags; progress evaluations every 1,600 iterations
                               on held-out placements, with the critic's ROC AUC on 1,000
                               uniform random grasps of the training blocks)
  python -m wce_mjx.evaluate  (DDPG, CE = the critic alone, DDPG-WCE; 20 episodes per block
                               on Table I's placements: 140 training, 220 test episodes; an
                               arm trained on another set is evaluated on the catalog,
                               EVAL_FLAGS)

(plus SL for the arms that train it: `sl`, `sl-12800`, whose DDPG is cut to 640 iterations,
DDPG_ITERATIONS) and writes learning_check.{md,json} under --out: per arm the critic's AUC,
the last progress evaluation's actor on held-out placements (the numbers to select arms on
are its training blocks'), the success of the actor, of the critic alone, of DDPG-WCE (and
SL) on Table I's training and test placements, the collected-grasp success of the second
half of the iterations and the training wall-clock; each arm's folder
keeps its Table I files and metrics.jsonl, so `python -m wce_mjx.lab.compare` pairs arms
episode by episode (same placements).

    python experiments/learning_check.py                        # the defaults, seed 0
    python experiments/learning_check.py --arms default,paper   # beside the paper's networks
    python experiments/learning_check.py --arms default --seeds 0,1

Arms (--arms, comma-separated): see ARMS below. A finished arm is not run again unless
--force; its run folder is experiments/runs/check-<arm>-s<seed>.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from wce_mjx import cli

ROOT = Path(__file__).resolve().parents[1]
# the scaled-down paper run that every arm shares: wce_mjx.train's `cpu` preset
SMALL = ["--preset", "cpu"]
G16 = ["--net.critic", "glimpse", "--net.crop_px", "16"]  # 16 samples over 24 cm: the 32 px
PROB = ["--ddpg.actor_objective", "probability"]  # image's own resolution; the old objective
DISTILL_LITE = ["--ddpg.search_in_training", "distill", "--ddpg.train_search.population", "16",
                "--ddpg.train_search.iterations", "2"]
# the defaults before the actor's shift augmentation became one (ddpg.actor_shift_m 0.08):
# the arms measured before it carry this, so that their flags still give their configs
NOSHIFT = ["--ddpg.actor_shift_m", "0"]
ARMS: dict[str, list[str]] = {  # arm -> its own flags
    "default": G16,  # the defaults: glimpse critic, logit objective, the actor's 8 cm shifts
    "aug-actor": [*G16, "--ddpg.actor_shift_m", "0.08"],  # the same, said explicitly
    "no-shift": [*G16, *NOSHIFT],  # the defaults without the actor's shifts
    "glimpse-logit": [*G16, *NOSHIFT, "--ddpg.actor_objective", "logit"],  # no-shift, explicit
    "glimpse-probability": [*G16, *NOSHIFT, *PROB],
    "paper": ["--net.critic", "paper", *NOSHIFT, *PROB],  # the paper's networks, plain DDPG
    "glimpse-coord": [*G16, *NOSHIFT, "--net.actor", "coord", *PROB],
    "coord": [*G16, *NOSHIFT, "--net.actor", "coord"],  # no-shift with a CoordConv actor
    "spatial": [*G16, *NOSHIFT, "--net.actor", "spatial"],  # ... a spatial-softmax actor
    "fmap": ["--net.critic", "fmap", "--net.fmap_strides", "1,2,1,1", "--net.patch_px", "7",
             *NOSHIFT, *PROB],
    "fmap-s1": ["--net.critic", "fmap", "--net.fmap_strides", "1,1,1,1", "--net.patch_px", "9",
                *NOSHIFT, *PROB],
    # search inside training (the paper's future work), each beside "no-shift" (mode off);
    # explore is cheap on a CPU, distill and both run a search per update
    **{f"search-{m}": [*G16, *NOSHIFT, "--ddpg.search_in_training", m]
       for m in ("explore", "distill", "both")},
    # distill with a search 5.7x cheaper (34 critic evaluations a state instead of 195), so
    # that a CPU runs it in ~20 minutes: a proxy for "distill", not the same arm
    "search-distill-lite": [*G16, *NOSHIFT, *DISTILL_LITE],
    # SL (the paper's supervised baseline): as many SL iterations as the other arms' DDPG, at
    # the check's batch 32 (the paper: 50,000 of each at batch 256); its DDPG is cut short
    # (DDPG_ITERATIONS: SL does not depend on it, evaluate only needs a run to read)
    "sl": [*G16, *NOSHIFT, "--train_sl", "true", "--sl.iterations", "3200"],
    "sl-12800": [*G16, *NOSHIFT, "--train_sl", "true", "--sl.iterations", "12800"],
    # the actor's generalisation gap: the replay's images moved by up to 8 cm (6 whole pixels
    # here) with the action moved by the same metres (wce_mjx.augment), for the actor's loss
    # (aug-actor, now the default) / separately for the critic's (aug-critic, beside no-shift)
    "aug-critic": [*G16, *NOSHIFT, "--ddpg.critic_shift_m", "0.08"],
    # on top of the default: the actor's trunk keeps an 8 x 8 map at 32 px (the map the
    # paper's strides give a 128 px image; the paper's strides leave 2 x 2 at 32 px)
    "actor-s2211": [*G16, "--net.actor_strides", "2,2,1,1"],
    # issue 37: five critics of independent initialisations (members of one ensemble, each on
    # every minibatch sample); its searches are swept by experiments/lcb_sweep.py
    "ens5": [*G16, "--net.critic_ensemble", "5"],
    # issue 36: the defaults with all 72 candidate contacts in MJX's solver (the cpu preset's
    # default before it kept the 16 deepest)
    "all-contacts": [*G16, "--env.max_contact_points", "-1"],
    # issue 36: the defaults with C MuJoCo as the world's physics (EnvConfig.impl native)
    "native": [*G16, "--env.impl", "native"],
    # issue 37's ensemble A/B in the native world, beside "native" (4x faster than ens5)
    "ens5-native": [*G16, "--net.critic_ensemble", "5", "--env.impl", "native"],
    # issue 37's separate preset, never the paper's: the defaults trained on
    # assets/polycubes.json, the paper's 7 training blocks and 40 generated polycubes
    # (assets/make_polycubes.py; none is, or shows from above, a test, novel or validation
    # shape), sampled uniformly, so the paper's 7 get 7/47 of the episodes. Its Table I is
    # evaluated on the catalog (EVAL_FLAGS), so its train column is the paper's 7 blocks and
    # its placements are every other arm's; its progress evaluations (the "actor, held out"
    # column, the critic AUC) average all 47 training objects: experiments/lcb_sweep.py's
    # heldout set is its number on the paper's 7, beside validation.json and novel.json
    "poly": [*G16, "--env.objects", "assets/polycubes.json"],
    # the same objects, with half of the training episodes drawn from the paper's 7 blocks
    # (assets/polycubes-half.json: their include_weight), so their critic keeps its share
    "poly-half": [*G16, "--env.objects", "assets/polycubes-half.json"],
    # both of issue 37's levers together: poly's objects and ens5's five critics
    "poly-ens5": [*G16, "--env.objects", "assets/polycubes.json", "--net.critic_ensemble", "5"],
    # poly's objects with every collected action DDPG-WCE's (search inside training), the
    # switch that lifted the paper preset on the GPU (experiments/results/sit-explore-gpu)
    "poly-explore": [*G16, "--env.objects", "assets/polycubes.json",
                     "--ddpg.search_in_training", "explore"],
    # issue 37: the defaults with every collected action DDPG-WCE's, the paper-scale arm that
    # with the wide search reaches 95.4% on the novel shapes
    # (experiments/results/sit-explore-wide-gpu)
    "explore": [*G16, "--ddpg.search_in_training", "explore"],
}
# arms whose Table I is evaluated with these wce_mjx.evaluate flags (default: the run's own set)
EVAL_FLAGS: dict[str, list[str]] = {a: ["--blocks", "assets/blocks.json"]
                                    for a in ("poly", "poly-half", "poly-ens5", "poly-explore")}
APPROACHES = ("DDPG", "CE", "DDPG-WCE")
DDPG_ITERATIONS = {"sl": 640, "sl-12800": 640}  # arms whose DDPG runs these, not --iterations


COMPILE_CACHE = ROOT / "experiments" / "runs" / "jax_cache"


def compile_cache_env() -> dict[str, str]:
    """The environment of the check's commands: one persistent compilation cache for every
    arm and seed (JAX_COMPILATION_CACHE_DIR, unless set), so that another seed of an arm, or
    an arm that shares programs with one run before, loads them instead of compiling. Programs
    with a host callback (C MuJoCo's physics) are never cached by JAX."""
    env = dict(os.environ)
    if not env.get("JAX_COMPILATION_CACHE_DIR"):
        COMPILE_CACHE.mkdir(parents=True, exist_ok=True)
        env.update(JAX_COMPILATION_CACHE_DIR=str(COMPILE_CACHE),
                   JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0.5",
                   JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0")
    return env


def trains_sl(flags: list[str]) -> bool:
    """Whether an arm's flags turn the SL phase on (SMALL turns it off)."""
    on = [flags[i + 1] for i in range(len(flags) - 1) if flags[i] == "--train_sl"]
    return bool(on) and on[-1].lower() in ("true", "1", "yes")


def run_arm(arm: str, seed: int, iterations: int, out: Path, force: bool) -> dict[str, Any]:
    """Train and evaluate one arm (or read its finished result) -> its table row."""
    iterations = DDPG_ITERATIONS.get(arm, iterations)
    name = f"check-{arm}-s{seed}"
    res = out / name
    row_path = res / "row.json"
    if row_path.exists() and not force:
        print(f"== {name}: done before ({row_path})", flush=True)
        return json.loads(row_path.read_text())
    py = sys.executable
    run_dir = ROOT / "experiments" / "runs" / name
    shutil.rmtree(run_dir, ignore_errors=True)  # this script's own run folder: start afresh
    t0 = time.time()
    subprocess.run([py, "-m", "wce_mjx.train", *SMALL, *ARMS[arm], "--seed", str(seed),
                    "--ddpg.iterations", str(iterations), "--eval_every", str(iterations // 2),
                    "--run_name", name], check=True, cwd=ROOT, env=compile_cache_env())
    train_s = time.time() - t0
    approaches = ("SL", *APPROACHES) if trains_sl(ARMS[arm]) else APPROACHES
    cfg = json.loads((run_dir / "config.json").read_text())
    physics = cfg.get("eval_physics") or cfg["env"]["impl"]  # the progress evaluations'
    # Table I in the training physics: C MuJoCo scores an MJX actor ~3 points lower on the
    # test blocks (experiments/results/learning-check/cross-physics/)
    subprocess.run([py, "-m", "wce_mjx.evaluate", "--run", name, "--episodes", "20",
                    "--approaches", ",".join(approaches), *EVAL_FLAGS.get(arm, []),
                    "--out", str(res)], check=True, cwd=ROOT, env=compile_cache_env())
    for f in ("metrics.jsonl", "config.json"):  # for wce_mjx.lab.compare
        shutil.copy(run_dir / f, res / f)
    recs = [json.loads(x) for x in (run_dir / "metrics.jsonl").read_text().splitlines()]
    evals = [r for r in recs if r["phase"] == "eval"]
    last = [r for r in recs if r["phase"] == "ddpg" and r["iteration"] > iterations // 2]
    table = json.loads((res / "table1.json").read_text())
    row = {"arm": arm, "seed": seed, "iterations": iterations, "flags": ARMS[arm],
           "eval_flags": EVAL_FLAGS.get(arm, []),
           "critic_auc": evals[-1].get("critic_auc"), "progress_evals": evals,
           "collected_success_2nd_half": sum(r["explore_reward"] for r in last) / len(last),
           "train_wall_s": train_s, "check_wall_s": time.time() - t0,
           "eval_physics": physics, "table_physics": cfg["env"]["impl"]}
    for a in approaches:
        for split in ("train", "test"):
            row[f"{a}_{split}"] = table["splits"][split][a]["rate"]
    res.mkdir(parents=True, exist_ok=True)
    row_path.write_text(json.dumps(row, indent=1))
    return row


PHYSICS = {"jax": "MJX", "native": "C MuJoCo", "warp": "MuJoCo Warp"}  # EnvConfig.impl


def _train_impl(row: dict[str, Any]) -> str:
    """The physics an arm trained in (its flags' --env.impl, else MJX)."""
    f = row["flags"]
    return next((f[i + 1] for i in range(len(f) - 1) if f[i] == "--env.impl"), "jax")


def markdown(rows: list[dict[str, Any]], card: str) -> str:
    pct = lambda v: f"{100 * v:.1f}%"  # noqa: E731
    lines = ["# CPU learning check", "",
             f"Machine: {card}. The paper's workspace scaled down (experiments/learning_check.py "
             "says how); 20 episodes per block of Table I's placements (140 training, 220 test "
             "episodes; a 95% interval is about +-8 points at 50%). Critic AUC: held-out ROC "
             "AUC on 1,000 uniform random grasps of the training blocks (0.5 = chance). CE is "
             "the critic alone (search from the middle of the box).", "",
             "Evaluated in: the physics of the progress evaluations (the held-out actor, "
             "the critic's AUC) / of Table I; an arm trains in MJX unless its flags say "
             "otherwise, and rows before the column existed evaluated both in their training "
             "physics. Check wall-clock: training and Table I's evaluation together.", "",
             "Actor, held out: the last progress evaluation's actor alone on 20 other held-out "
             "placements per block (train / test blocks; the placements to select arms on are "
             "the training blocks'). SL: only arms that train it.", "",
             "| arm | seed | iterations | critic AUC | actor, held out train / test | "
             "DDPG train / test | CE train / test | DDPG-WCE train / test | SL train / test | "
             "collected success, 2nd half | evaluated in | train wall-clock | "
             "check wall-clock |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        auc = "-" if r["critic_auc"] is None else f"{r['critic_auc']:.3f}"
        last = r["progress_evals"][-1] if r.get("progress_evals") else {}
        held = (f"{pct(last['actor_success'])} / {pct(last['test_actor_success'])}"
                if "test_actor_success" in last else "-")
        sl = f"{pct(r['SL_train'])} / {pct(r['SL_test'])}" if "SL_train" in r else "-"
        lines.append(
            f"| {r['arm']} | {r['seed']} | {r['iterations']} | {auc} | {held} | "
            + " | ".join(f"{pct(r[f'{a}_train'])} / {pct(r[f'{a}_test'])}" for a in APPROACHES)
            + f" | {sl} | {pct(r['collected_success_2nd_half'])} | "
            + f"{PHYSICS.get(r.get('eval_physics') or _train_impl(r), '?')} / "
            + f"{PHYSICS.get(r.get('table_physics', r.get('eval_physics')) or _train_impl(r))} | "
            + f"{r['train_wall_s']:.0f} s | "
            + (f"{r['check_wall_s']:.0f} s |" if "check_wall_s" in r else "- |"))
    flags = {r["arm"]: " ".join(r["flags"]) + (f" (evaluate: {' '.join(r['eval_flags'])})"
                                                if r.get("eval_flags") else "") for r in rows}
    lines += ["", "Each arm's own flags (on top of the shared small run):", ""]
    lines += [f"- {arm}: `{f}`" for arm, f in flags.items()]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = cli.ArgumentParser(prog="python experiments/learning_check.py",
                           description=__doc__.split("\n\n")[0],
                           epilog="Arms: " + "; ".join(f"{k}: {' '.join(v)}"
                                                       for k, v in ARMS.items()))
    p.add_argument("--arms", default="default", help="comma-separated arms (default: default)")
    p.add_argument("--seeds", default="0", help="comma-separated training seeds")
    p.add_argument("--iterations", type=int, default=3200,
                   help="DDPG iterations per arm (a multiple of 640)")
    p.add_argument("--out", default=str(ROOT / "experiments" / "results" / "learning-check"))
    p.add_argument("--force", action="store_true", help="rerun arms that finished before")
    args = p.parse_args(argv)
    arms = [a for a in args.arms.split(",") if a]
    bad = [a for a in arms if a not in ARMS]
    if bad:
        p.error(f"--arms: unknown {bad}; known: {', '.join(ARMS)}")
    if args.iterations <= 0 or args.iterations % 640:
        p.error(f"--iterations: must be a positive multiple of 640, got {args.iterations}")
    seeds = [int(s) for s in args.seeds.split(",") if s]
    out = Path(args.out)
    rows = []
    for arm in arms:
        for seed in seeds:
            rows.append(run_arm(arm, seed, args.iterations, out, args.force))
            # the table so far, after every arm (a run cut short keeps what it did)
            every = sorted((json.loads(f.read_text()) for f in out.glob("*/row.json")),
                           key=lambda r: (r["arm"], r["seed"], r["iterations"]))
            card = f"CPU {platform.machine()} x{os.cpu_count()} cores"
            (out / "learning_check.md").write_text(markdown(every, card))
            (out / "learning_check.json").write_text(json.dumps(every, indent=1))
    print((out / "learning_check.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
