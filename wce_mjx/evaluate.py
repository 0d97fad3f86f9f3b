"""`python -m wce_mjx.evaluate` (`make eval`): the five approaches of Table I on every block.

Every approach sees the same block placements (common random numbers: one placement key for
the whole evaluation) and, for the searches, the same sampling noise, so differences between
approaches are paired episode by episode. Per block `episodes` placements (paper: 100); every
seed of the run is evaluated on the same placements. The statistics are `wce_mjx.stats`'s
(per split: the catalog's train = 7 blocks, test = 11 blocks; an object set with novel
objects, `--blocks assets/novel.json`, adds a novel column; nothing trains or tunes on it).

Writes `experiments/results/<run>/table1.md`, `table1.json`, `table1_per_block.csv` and
`table1_outcomes.npz` (every episode's outcome, for pairing runs: `wce_mjx.lab.compare`)
with `wce_mjx.report`.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from wce_mjx import blocks, cli, params, report, runs, sharding, stats
from wce_mjx.config import ConfigError, EvalConfig
from wce_mjx.env import GraspEnv
from wce_mjx.evaluator import SEARCH_SWITCHES, Evaluator, make_episodes

APPROACHES = tuple(report.PAPER_TABLE1)  # Table I's approaches, in the paper's order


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


def load(run: str, objects: str | None = None) -> tuple[Any, Any, dict[str, Any], Path]:
    """(env, nets, params, run_dir) of a trained run; `objects`: evaluate on this object set
    instead of the run's own (the networks take any object: image in, grasp out)."""
    run_dir = runs.resolve_run(run)
    loaded = params.load(run_dir)
    env_cfg = loaded["config"].env
    if objects is not None:
        env_cfg = dataclasses.replace(env_cfg, objects=objects)
    return GraspEnv(env_cfg), loaded["nets"], loaded, run_dir


def add_run_args(parser: argparse.ArgumentParser) -> None:
    """--run, --blocks and --out, as every command that reads a trained run takes them."""
    parser.add_argument("--run", default="latest",
                        help="run folder (name under experiments/runs/, path, or 'latest')")
    parser.add_argument("--blocks", default=None, metavar="PATH",
                        help="object set file to evaluate on (docs/objects.md; e.g. "
                             "assets/novel.json adds a novel column); default: the run's own "
                             "set (the paper's 18 blocks)")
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
    summary = stats.summarise(rewards, objects=env.objects)
    seeds = max(int(v.shape[0]) for k, v in rewards.items() if not k.startswith("_"))
    meta = report.meta_for(run_dir, cfg, seeds, time.time() - t0, params.get("trained"))
    out_dir = Path(args.out) if args.out else runs.RESULTS / run_dir.name
    markdown = report.table1_markdown(summary, meta)
    report.write_results(out_dir, "table1", summary, meta, markdown, rewards)
    print(markdown)
    print(f"wrote {out_dir}/table1.md, table1.json, table1_per_block.csv, table1_outcomes.npz "
          f"({time.time() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
