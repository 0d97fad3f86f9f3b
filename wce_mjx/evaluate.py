"""`python -m wce_mjx.evaluate` (`make eval`): the five approaches of Table I on every block.

Every approach sees the same block placements (common random numbers: one placement key for
the whole evaluation) and, for the searches, the same sampling noise, so differences between
approaches are paired episode by episode. Per block `episodes` placements (paper: 100); every
seed of the run is evaluated on the same placements. The statistics are `wce_mjx.stats`'s
(per split: the catalog's train = 7 blocks, test = 11 blocks; an object set with novel
objects, `--blocks assets/novel.json`, adds a novel column; nothing trains or tunes on it).

Writes `experiments/results/<run>/table1.md`, `table1.json`, `table1_per_block.csv` and
`table1_outcomes.npz` (every episode's outcome, for pairing runs: `wce_mjx.lab.compare`)
with `wce_mjx.report`. `Resumable` is the same evaluation chunk by chunk, every finished chunk
kept on disk (`make reproduce`'s evaluation stages).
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
from wce_mjx.config import IMPLS, ConfigError, EvalConfig
from wce_mjx.env import GraspEnv
from wce_mjx.evaluator import LCB, SEARCHES, WIDE, WIDE_SEARCH, ChunkStore, Evaluator, make_episodes

APPROACHES = tuple(report.PAPER_TABLE1)  # Table I's approaches, in the paper's order
# rows beyond the paper's, after them: LCB (by default for an ensemble critic) and WIDE
# (asked for by --approaches: the paper's DDPG-WCE with a wider search, evaluator.WIDE_SEARCH)
BEYOND = (LCB, WIDE)
# the search switches are set per approach / variant, so no command takes them as flags
EVAL_SKIP = ("search.actor_init", "search.weighted", "search.record_best")


def evaluate(env: Any, nets: Any, params: dict[str, Any], cfg: EvalConfig,
             approaches: tuple[str, ...], progress: bool = True,
             devices: int | None = None) -> dict[str, np.ndarray]:
    """Rewards [S, 18 * episodes] of every approach, on shared placements; the episode axis
    is split over `devices` devices (default: all). `cfg` is trusted to be valid
    (`EvalConfig.validate`; the command line validates its own)."""
    for a in approaches:
        if a not in APPROACHES and a not in SEARCHES:
            known = list(dict.fromkeys(APPROACHES + tuple(SEARCHES)))
            raise ConfigError(f"approaches: unknown approach {a!r}; known: {known}")
    ev = Evaluator(env, nets, params, cfg, sharding.mesh_for(devices))
    episodes = make_episodes(env, cfg)
    out = {}
    for a in tqdm(approaches, desc="approaches", disable=not progress):
        out[a] = ev.outcomes(ev.actions(a, episodes), episodes)
    out["_block_ids"] = episodes.block_ids
    return out


def load(run: str | Path | tuple[Path, ...], objects: str | None = None,
         physics: str | None = None) -> tuple[Any, Any, dict[str, Any], tuple[Path, ...]]:
    """(env, nets, params, run_dirs) of a trained run, or of several runs of one experiment
    whose seeds are evaluated together (`run`: a comma-separated list, `runs.resolve_runs`;
    `params.load_runs`); `objects`: evaluate on this object set instead of the run's own (the
    networks take any object: image in, grasp out); `physics`: simulate the grasps with this
    `EnvConfig.impl` instead of the run's own (the same scene; the implementations' outcomes
    agree on 95.6-100% of grasps, experiments/results/agree-native-cpu/)."""
    run_dirs = run if isinstance(run, tuple) else runs.resolve_runs(str(run))
    loaded = params.load_runs(run_dirs)
    env_cfg = loaded["config"].env
    if objects is not None:
        blocks.load(objects)  # a bad set file fails here, before any compile
        env_cfg = dataclasses.replace(env_cfg, objects=objects)
    if physics is not None:
        env_cfg = env_cfg.with_impl(physics)
        env_cfg.validate()
    return GraspEnv(env_cfg), loaded["nets"], loaded, run_dirs


def table_approaches(nets: Any) -> tuple[str, ...]:
    """Table I's rows for these networks: the paper's, and LCB for an ensemble critic."""
    return APPROACHES + ((LCB,) if nets.ensemble > 1 else ())


class Resumable:
    """One Evaluator, one set of placements and one chunk store (`evaluator.ChunkStore` at
    `store`: the finished chunks of actions and grasps, keyed by the parameters they came
    from) for every evaluation of these runs' seeds on `objects`: a stopped evaluation
    continues, and one run again recomputes nothing the store holds. `before_chunk(where)`
    runs before every chunk the store lacks (it may raise to stop); `log` takes progress
    lines."""

    def __init__(self, run_dirs: tuple[Path, ...], objects: str, cfg: EvalConfig, store: Path,
                 before_chunk: Callable[[str], None], log: Callable[[str], None]):
        self.run_dirs, self.cfg, self.log, self.before_chunk = run_dirs, cfg, log, before_chunk
        self.env, self.nets, self.params, _ = load(run_dirs, objects)
        self.ev = Evaluator(self.env, self.nets, self.params, cfg)
        self.episodes = make_episodes(self.env, cfg)
        self.store = ChunkStore(store, before_chunk=self._before_chunk)
        self.computed = 0  # chunks computed by this object (not found in the store)

    def _before_chunk(self, where: str) -> None:
        self.before_chunk(where)
        self.computed += 1

    def reload(self) -> None:
        """The runs' newest parameters (after more training): the same compiled programs."""
        self.params = params.load_runs(self.run_dirs)
        self.ev.params = self.params

    def run(self, names: tuple[str, ...], tag: str) -> dict[str, np.ndarray]:
        """Rewards [S, E] of each approach (and `_block_ids`), as `evaluate`; whatever
        `before_chunk` raises stops it at a chunk boundary, every finished chunk stored."""
        t0, out = time.time(), {}
        for i, name in enumerate(names):
            before = self.computed
            acts = self.ev.actions(name, self.episodes, self.store)
            out[name] = self.ev.outcomes(acts, self.episodes, self.store, name)
            done = time.time() - t0
            eta = done / (i + 1) * (len(names) - i - 1)
            self.log(f"{tag}: {name} ({i + 1}/{len(names)}, {self.computed - before} chunks "
                     f"computed, the rest held) after {done:.1f} s"
                     + (f", ETA {eta:.0f} s" if i + 1 < len(names) else ""))
        out["_block_ids"] = self.episodes.block_ids
        return out

    def meta(self, wall_s: float) -> dict[str, Any]:
        """`report.meta_for` of these runs, parameters and EvalConfig."""
        return report.meta_for(self.run_dirs, self.cfg, self.params, wall_s,
                               objects=self.env.config.objects)


def out_dir(args: argparse.Namespace, run_dirs: tuple[Path, ...]) -> Path:
    """--out, or experiments/results/<the runs' name> (`runs.runs_name`)."""
    return Path(args.out) if args.out else runs.RESULTS / runs.runs_name(run_dirs)


def run_command(prog: str, description: str) -> cli.Command:
    """The command line shared by evaluate and ablate: --run (one run or several seeds of
    one experiment), --blocks, --out, --devices, --distributed and every EvalConfig field but
    the search switches (set per approach / variant)."""
    cmd = cli.Command(prog=prog, description=description)
    cmd.add_run()
    cmd.add_blocks("object set file to evaluate on (docs/objects.md; e.g. assets/novel.json "
                   "adds a novel column); default: the run's own set (the paper's 18 blocks)")
    cmd.add_out("results folder (default experiments/results/<run name>; several runs: "
                "their names joined by '+')")
    cmd.add("--physics", default=None, choices=IMPLS,
            help="simulate the grasps with this physics (EnvConfig.impl) instead of the "
                 "run's own; native (C MuJoCo) is a CPU's fastest")
    sharding.add_device_args(cmd.parser)
    cmd.add_configs(EvalConfig, skip=EVAL_SKIP)
    return cmd


def parse_run(args: argparse.Namespace) -> tuple[EvalConfig, tuple[Any, Any, dict, tuple]]:
    """The EvalConfig and the loaded run(s) of `run_command`'s flags; ConfigError on bad
    input and CheckpointError on a missing or corrupt run, both before any compile."""
    sharding.setup(args)
    cfg = cli.apply(EvalConfig(), cli.overrides(args, EvalConfig, skip=EVAL_SKIP))
    cfg.validate()
    sharding.resolve_devices(args.devices)
    if args.blocks is not None:
        blocks.load(args.blocks)  # a bad set file is reported before a missing run
    return cfg, load(args.run, args.blocks, args.physics)


def main(argv: list[str] | None = None) -> int:
    cmd = run_command(
        "python -m wce_mjx.evaluate",
        "Evaluate SL, DDPG, CE, DDPG-CE and DDPG-WCE of a training run (or of several runs "
        "of one experiment, their seeds together) on every object of its set (the paper's "
        "18 blocks, or --blocks) (Table I); writes experiments/results/<run>/table1.{md,json}, "
        "table1_per_block.csv and table1_outcomes.npz (per-episode outcomes).")
    cmd.add("--approaches", default=None,
            help=f"comma-separated subset of {','.join(APPROACHES + BEYOND)} (default: the "
                 f"paper's, and {LCB} for a run whose critic is an ensemble; {WIDE}: "
                 f"DDPG-WCE searching {WIDE_SEARCH['iterations']} x "
                 f"{WIDE_SEARCH['population']} samples from variance "
                 f"{WIDE_SEARCH['init_var']}, not the paper's)")
    return cmd.run(_main, argv)


def _main(args: argparse.Namespace) -> int:
    given = None if args.approaches is None else tuple(
        a for a in args.approaches.split(",") if a)
    bad = [a for a in given or () if a not in APPROACHES + BEYOND]
    if given is not None and (bad or not given):
        raise ConfigError(f"--approaches: unknown {bad}; known: {list(APPROACHES + BEYOND)}")
    cfg, (env, nets, params, run_dirs) = parse_run(args)
    approaches = given or table_approaches(nets)
    if "sl" not in params and "SL" in approaches and given is None:
        print(f"warning: {runs.runs_name(run_dirs)} has no SL parameters (train_sl=false, or "
              f"the run stopped before SL); evaluating the other approaches", file=sys.stderr)
        approaches = tuple(a for a in approaches if a != "SL")
    t0 = time.time()
    rewards = evaluate(env, nets, params, cfg, approaches, devices=args.devices)
    summary = stats.summarise(rewards, objects=env.objects)
    meta = report.meta_for(run_dirs, cfg, params, time.time() - t0, env.config.impl,
                           env.config.objects)
    out = out_dir(args, run_dirs)
    markdown = report.table1_markdown(summary, meta)
    report.write_results(out, "table1", summary, meta, markdown, rewards)
    print(markdown)
    print(f"wrote {out}/table1.md, table1.json, table1_per_block.csv, table1_outcomes.npz "
          f"({time.time() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
