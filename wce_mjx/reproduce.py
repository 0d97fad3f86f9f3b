"""`python -m wce_mjx.reproduce` (`make reproduce`): the paper's whole experiment, resumable.

Stages, in order, each writing its results into the results folder the moment it ends (so any
prefix of the run is usable on its own):

  ddpg       DDPG for every seed (one compiled program), with progress evaluations for the
             training curves (`wce_mjx.train.train`)
  table1     DDPG, CE, DDPG-CE, DDPG-WCE on every object of the evaluation set (default
             assets/novel.json: the paper's 18 blocks plus a novel column), shared placements,
             paired McNemar tests (`wce_mjx.evaluate`'s files: table1.md/json/csv/npz)
  ablation   WCE without each enhancement, and CE (Figs. 4, 5); DDPG-WCE and CE are table1's
             episodes, not run twice
  figures    Figs. 1, 2 and the training curves
  sl         the supervised baseline (`--sl_seeds`, default 1)
  table1_sl  Table I again with SL's row (the other rows' episodes are kept, not rerun)
  export     the trained parameters alone, small enough to move (`<run>/export/`)

SL comes after the DDPG results because it is the baseline: a run cut short still has
DDPG-WCE's Table I and ablation.

`provenance.json` in the results folder records, per stage, its wall-clock, the XLA programs it
compiled (count and seconds; persistent-cache hits apart), the card, the date and the commit.

Resuming: the same command run again continues where it stopped. Training resumes from its
newest checkpoint; an evaluation stage keeps its finished approaches and grasp chunks in
`<run>/reproduce/`; a finished stage is skipped, unless an earlier stage had to run again.
This holds on another machine too once the run folder is copied over (the results folder is
rebuilt from it if missing). JAX's persistent compilation cache lives in `<run>/jax_cache/`,
so a resumed command does not compile again.

`--time-limit MIN` covers the whole command: training stops after the chunk that ends past
it (with a checkpoint), an evaluation stage after the approach or grasp chunk that ends past
it, and no new stage starts. Exit status: 0 finished, 130 stopped by the time limit
(resumable), 1 a run or checkpoint error, 2 bad input (reported before anything compiles).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np

from wce_mjx import (
    ablate,
    blocks,
    checkpoints,
    cli,
    evaluate,
    evaluator,
    figures,
    params,
    report,
    runs,
    stats,
    train,
)
from wce_mjx.config import ConfigError, EvalConfig, TrainConfig
from wce_mjx.env import batch_grasp

STAGES = ("ddpg", "table1", "ablation", "figures", "sl", "table1_sl", "export")
ABLATION_ONLY = tuple(v for v in ablate.VARIANTS if v not in evaluate.APPROACHES)
NOVEL_SET = blocks.ASSET.parent / "novel.json"
STOPPED = 130

# What the experiment adds to a training preset: 5 seeds of DDPG, 1 of SL, progress
# evaluations for the curves; and episodes per block of the final evaluation (paper: 100).
EXPERIMENT = {
    "paper": dict(train={"seeds": 5, "sl_seeds": 1, "eval_every": 5000, "eval_episodes": 20,
                         "eval_auc_grasps": 2000}, episodes=100),
    "cpu": dict(train={"seeds": 2, "sl_seeds": 1}, episodes=20),
    "smoke": dict(train={"seeds": 2, "sl_seeds": 1}, episodes=1),
}
EVAL_SKIP = ("search.actor_init", "search.weighted", "search.record_best")  # set per approach


class Stopped(Exception):
    """The time limit passed at a stage or chunk boundary; the run is resumable."""


# ----------------------------------------------------------------------------- settings


@dataclasses.dataclass(frozen=True)
class Plan:
    """Everything the command was asked for, resolved and validated before any compile."""

    train: TrainConfig
    eval: EvalConfig
    run_dir: Path
    out: Path
    eval_objects: str  # the object set Table I and the ablation evaluate on
    deadline: float | None  # time.time() past which nothing new starts

    def settings(self) -> dict[str, Any]:
        """What a results folder must have been made with to be continued."""
        return {"train": cli.to_dict(self.train), "eval": cli.to_dict(self.eval),
                "eval_objects": self.eval_objects}

    def left_s(self) -> float | None:
        return None if self.deadline is None else self.deadline - time.time()

    def check_time(self, where: str) -> None:
        if self.deadline is not None and time.time() > self.deadline:
            raise Stopped(where)


def _diff(saved: Any, given: Any, path: str = "") -> list[str]:
    """Dotted paths where two to_dict trees differ."""
    if isinstance(saved, dict) and isinstance(given, dict):
        return [d for k in sorted(set(saved) | set(given))
                for d in _diff(saved.get(k), given.get(k), f"{path}.{k}" if path else k)]
    return [] if saved == given else [f"{path} (saved {saved!r}, given {given!r})"]


def _check_superset(train_set: blocks.ObjectSet, eval_set: blocks.ObjectSet) -> None:
    """The evaluation set must hold the training set's objects under the same ids."""
    have = {b.id: b.name for b in eval_set.blocks}
    missing = [f"{b.id} {b.name}" for b in train_set.blocks if have.get(b.id) != b.name]
    if missing:
        raise ConfigError(f"--novel: {eval_set.path.name} lacks objects of the training set "
                          f"{train_set.path.name} (id name: {', '.join(missing)}); use a set "
                          f"that includes it, or --novel none")


def make_plan(args: argparse.Namespace) -> Plan:
    """The resolved settings; raises ConfigError on bad input (nothing is compiled here)."""
    given = cli.overrides(args, TrainConfig, skip=("preset",))
    if args.blocks is not None:
        given["env.objects"] = args.blocks
    extra = EXPERIMENT.get(args.preset, {"train": {}, "episodes": EvalConfig().episodes})
    cfg = cli.apply(train.PRESETS[args.preset](), {**extra["train"], **given})
    if not cfg.run_name:
        cfg = dataclasses.replace(cfg, run_name=args.preset)
    cfg.validate()
    eval_given = cli.overrides(args, EvalConfig, skip=EVAL_SKIP)
    ecfg = cli.apply(EvalConfig(episodes=extra["episodes"]), eval_given)
    ecfg.validate()
    train_set = blocks.load(cfg.env.objects)
    if args.novel == "none":
        eval_objects = cfg.env.objects
    else:
        eval_objects = args.novel
        _check_superset(train_set, blocks.load(eval_objects))
    run_dir = runs.RUNS / cfg.run_name
    out = Path(args.out) if args.out else runs.RESULTS / cfg.run_name
    if (run_dir / "config.json").exists():
        saved = cli.to_dict(runs.load_config(run_dir))
        diff = _diff(saved, cli.to_dict(cfg))
        if diff:
            raise ConfigError(f"{run_dir} was made with other settings: {'; '.join(diff)}. "
                              f"Run the command it was made with, or pass --run_name NEW")
    deadline = None if args.time_limit is None else time.time() + 60.0 * args.time_limit
    plan = Plan(cfg, ecfg, run_dir, out, str(eval_objects), deadline)
    manifest = out / "reproduce.json"
    if manifest.exists():
        saved = json.loads(manifest.read_text()).get("settings", {})
        diff = _diff(saved, json.loads(json.dumps(plan.settings())))
        if diff:
            raise ConfigError(f"{out} holds results made with other settings: "
                              f"{'; '.join(diff[:5])}. Use another --out, or remove it")
    return plan


# ----------------------------------------------------------------------------- provenance


class Provenance:
    """`provenance.json` of the results folder: the command and, per stage, its status,
    wall-clock, compiles, card, date and commit (a stage run in several commands keeps one
    entry per command under `calls`)."""

    def __init__(self, out: Path, plan: Plan, argv: list[str]):
        self.path = out / "provenance.json"
        self.data = json.loads(self.path.read_text()) if self.path.exists() else {}
        self.data.setdefault("stages", {})
        self.data["command"] = "python -m wce_mjx.reproduce " + shlex.join(argv)
        out.mkdir(parents=True, exist_ok=True)
        (out / "reproduce.json").write_text(json.dumps(
            {"command": self.data["command"], "settings": plan.settings()}, indent=2))

    def done(self, stage: str) -> bool:
        return self.data["stages"].get(stage, {}).get("status") == "done"

    def record(self, stage: str, status: str, wall_s: float, compiles: dict[str, Any],
               **extra: Any) -> None:
        entry = self.data["stages"].setdefault(stage, {"calls": []})
        call = {"status": status, "wall_s": round(wall_s, 2), "compiles": compiles,
                **runs.provenance(), **extra}
        entry["calls"].append(call)
        entry.update(status=status, wall_s=round(sum(c["wall_s"] for c in entry["calls"]), 2),
                     **{k: call[k] for k in ("card", "date", "commit")}, **extra)
        self.write()

    def write(self) -> None:
        self.path.write_text(json.dumps(self.data, indent=2))


# ----------------------------------------------------------------------------- evaluation


class EvalState:
    """Actions and rewards of one evaluation stage, saved after every approach and grasp chunk
    (`<run>/reproduce/<stage>.npz`), so a stopped stage continues where it was."""

    def __init__(self, path: Path):
        self.path = path
        self.arrays: dict[str, np.ndarray] = {}
        if path.exists():
            with np.load(path, allow_pickle=False) as f:
                self.arrays = {k: f[k] for k in f.files}

    def save(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".tmp.npz")
        np.savez(tmp, **self.arrays)
        tmp.replace(self.path)  # atomic: a kill never leaves half a file


class Evaluation:
    """One Evaluator and one set of placements for every evaluation stage of the command."""

    def __init__(self, plan: Plan):
        self.plan = plan
        self.env, self.nets, self.params, _ = evaluate.load(str(plan.run_dir), plan.eval_objects)
        self.ev = evaluator.Evaluator(self.env, self.nets, self.params, plan.eval)
        self.episodes = evaluator.make_episodes(self.env, plan.eval)
        # one grasp program for every approach and seed: fixed, padded chunks
        self.chunk = evaluator.grasp_batch(plan.eval.grasp_chunk)

    def reload(self) -> None:
        """The run's newest parameters (after a training stage)."""
        self.params = params.load(self.plan.run_dir)
        self.ev.params = self.params

    def run(self, names: tuple[str, ...], state: EvalState,
            log: Callable[[str], None]) -> dict[str, np.ndarray]:
        """Rewards [S, E] of each approach; stops (Stopped) past the plan's deadline at an
        approach or grasp-chunk boundary, with everything done so far saved in `state`."""
        t0 = time.time()
        e = len(self.episodes.block_ids)
        out = {}
        for i, name in enumerate(names):
            if f"actions/{name}" not in state.arrays:
                self.plan.check_time(f"before the actions of {name}")
                state.arrays[f"actions/{name}"] = np.asarray(self.ev.actions(name,
                                                                             self.episodes))
                state.save()
                log(f"actions of {name} ({i + 1}/{len(names)}) after {time.time() - t0:.1f} s")
            acts = state.arrays[f"actions/{name}"]  # [S, E, 3]
            flat = acts.reshape(-1, 3)
            episode = np.tile(np.arange(e), acts.shape[0])
            n = len(flat)
            rewards = state.arrays.get(f"rewards/{name}", np.full(n, -1, np.int8))
            chunks = -(-n // self.chunk)
            t_grasp, ran = time.time(), 0
            for c in range(chunks):
                lo, hi = c * self.chunk, min((c + 1) * self.chunk, n)
                if (rewards[lo:hi] >= 0).all():
                    continue
                self.plan.check_time(f"before grasp chunk {c + 1}/{chunks} of {name}")
                pad = self.chunk - (hi - lo)  # the last chunk repeats its last item
                idx = np.concatenate([episode[lo:hi], np.repeat(episode[hi - 1], pad)])
                a = np.concatenate([flat[lo:hi], np.repeat(flat[hi - 1:hi], pad, 0)])
                states = jax.tree_util.tree_map(lambda x, idx=idx: x[idx], self.episodes.states)
                r, _ = batch_grasp(self.env, states, jax.numpy.asarray(a))
                rewards[lo:hi] = np.asarray(r)[: hi - lo] > 0.5
                state.arrays[f"rewards/{name}"] = rewards
                state.save()
                ran += 1
                eta = (time.time() - t_grasp) / ran * (chunks - c - 1)
                log(f"grasps of {name}: {hi}/{n} after {time.time() - t0:.1f} s"
                    + (f", ETA {eta:.0f} s" if c + 1 < chunks else ""))
            out[name] = rewards.reshape(acts.shape[:2]).astype(np.float32)
        out["_block_ids"] = self.episodes.block_ids
        return out


# ----------------------------------------------------------------------------- stages


class Reproduction:
    """The stages of one command over one plan."""

    def __init__(self, plan: Plan, argv: list[str]):
        self.plan = plan
        self.prov = Provenance(plan.out, plan, argv)
        self._evaluation: Evaluation | None = None

    def log(self, msg: str) -> None:
        left = self.plan.left_s()
        budget = "" if left is None else f" [{max(left, 0) / 60:.1f} min left]"
        print(f"[reproduce] {msg}{budget}", flush=True)

    def evaluation(self) -> Evaluation:
        if self._evaluation is None:
            self._evaluation = Evaluation(self.plan)
        return self._evaluation

    def done(self, stage: str) -> bool:
        """Finished before, with its results still in the results folder."""
        files = {"ddpg": ["metrics.jsonl"], "table1": ["table1.json", "table1_outcomes.npz"],
                 "ablation": ["ablation.json", "ablation_outcomes.npz"],
                 "figures": ["figures.json"], "table1_sl": ["table1.json"]}.get(stage, [])
        return (self.prov.data["stages"].get(stage, {}).get("status") in ("done", "skipped")
                and all((self.plan.out / f).exists() for f in files))

    def run(self) -> int:
        rerun = False  # a stage that runs makes every later one run again (its inputs may
        for stage in STAGES:  # have changed; evaluations then reuse their saved episodes)
            if not rerun and self.done(stage):
                self.log(f"{stage}: done before")
                continue
            rerun = True
            if stage in ("sl", "table1_sl") and not self.plan.train.train_sl:
                self.prov.record(stage, "skipped", 0.0, {}, why="train_sl false")
                continue
            t0 = time.time()
            counter = runs.CompileCounter()
            try:
                with counter:
                    self.plan.check_time(f"before stage {stage}")
                    self.log(f"{stage}: starting")
                    extra = getattr(self, f"stage_{stage}")() or {}
            except Stopped as e:
                self.prov.record(stage, "stopped", time.time() - t0, counter.summary(),
                                 stopped=str(e))
                self.log(f"time limit reached ({e}); the same command continues from here")
                return STOPPED
            self.prov.record(stage, "done", time.time() - t0, counter.summary(), **extra)
            self.log(f"{stage}: done in {time.time() - t0:.1f} s "
                     f"({counter.count} compiles, {counter.seconds:.1f} s)")
        self.log(f"finished: {self.plan.out}")
        return 0

    def _copy_run_files(self) -> None:
        for f in ("config.json", "metrics.jsonl", "segments.jsonl", "summary.json"):
            if (self.plan.run_dir / f).exists():
                shutil.copy(self.plan.run_dir / f, self.plan.out / f)

    def _train(self, phase: str) -> dict[str, Any]:
        summary = train.train(self.plan.train, self.plan.run_dir, time_limit_s=self.plan.left_s(),
                              only=(phase,))
        self._copy_run_files()
        if summary.get("stopped"):
            raise Stopped(f"{phase} training reached the time limit at a chunk boundary")
        s = summary["phases"][phase]
        if self._evaluation is not None:  # new parameters, the same compiled programs
            self._evaluation.reload()
        return {"iteration": s["iteration"], "total_wall_s": s["total_wall_s"]}

    def stage_ddpg(self) -> dict[str, Any]:
        return self._train("ddpg")

    def stage_sl(self) -> dict[str, Any]:
        return self._train("sl")

    def stage_export(self) -> dict[str, Any]:
        return {"export": str(params.export(self.plan.run_dir))}

    def _evaluate(self, tag: str, names: tuple[str, ...], reuse: dict[str, np.ndarray]
                  ) -> tuple[dict[str, np.ndarray], dict[str, Any], Evaluation, float]:
        t0 = time.time()
        ev = self.evaluation()
        state = EvalState(self.plan.run_dir / "reproduce" / f"{tag}.npz")
        todo = tuple(n for n in names if n not in reuse)
        rewards = {**ev.run(todo, state, lambda m: self.log(f"{tag}: {m}")),
                   **{k: v for k, v in reuse.items() if k in names}}
        rewards = {n: rewards[n] for n in names} | {"_block_ids": ev.episodes.block_ids}
        summary = stats.summarise(rewards, objects=ev.env.objects)
        return rewards, summary, ev, time.time() - t0

    def _table1(self, names: tuple[str, ...]) -> dict[str, Any]:
        rewards, summary, ev, wall = self._evaluate("table1", names, {})
        meta = report.meta_for(self.plan.run_dir, self.plan.eval, int(rewards["DDPG"].shape[0]),
                                 wall, ev.params.get("trained"))
        md = report.table1_markdown(summary, meta)
        report.write_results(self.plan.out, "table1", summary, meta, md, rewards)
        print(md, flush=True)
        return {"approaches": list(names), "episodes": int(len(ev.episodes.block_ids))}

    def stage_table1(self) -> dict[str, Any]:
        return self._table1(tuple(a for a in evaluate.APPROACHES if a != "SL"))

    def stage_table1_sl(self) -> dict[str, Any]:
        figures.training_curves(self.plan.run_dir, self.plan.out / "training_curves.png")
        return self._table1(evaluate.APPROACHES)

    def stage_ablation(self) -> dict[str, Any]:
        table1 = report.load_outcomes(self.plan.out / "table1_outcomes.npz")
        reuse = {k: table1[k].astype(np.float32) for k in ablate.VARIANTS if k in table1}
        rewards, summary, ev, wall = self._evaluate("ablation", ablate.VARIANTS, reuse)
        meta = report.meta_for(self.plan.run_dir, self.plan.eval,
                                 int(rewards[ablate.VARIANTS[0]].shape[0]), wall,
                                 ev.params.get("trained"))
        md = report.ablation_markdown(summary, meta)
        report.write_results(self.plan.out, "ablation", summary, meta, md, rewards)
        rates = stats.per_block_rates(rewards, ev.env.objects)
        r = self.plan.eval.search.iterations
        for split, name, title in ablate.FIGURES:
            if split in summary["splits"]:
                figures.ablation_bars(rates, split, self.plan.out / name, f"{title} (R = {r})",
                            ev.env.objects)
        print(md, flush=True)
        return {"reused_from_table1": sorted(reuse)}

    def stage_figures(self) -> dict[str, Any]:
        ev = self.evaluation()
        out = self.plan.out
        critic0 = jax.tree_util.tree_map(lambda x: x[0], ev.params["critic"])
        info = {"fig1": figures.fig1(ev.env, ev.nets, critic0, out / "fig1_q_map.png",
                                     ev.env.objects.split_ids("test")[0]),
                "fig2": figures.fig2(out / "fig2_ce_vs_wce.png"),
                "curves": figures.training_curves(self.plan.run_dir,
                                                  out / "training_curves.png")}
        (out / "figures.json").write_text(json.dumps(info, indent=2))
        return {}


# ----------------------------------------------------------------------------- command line


def parser() -> argparse.ArgumentParser:
    p = cli.ArgumentParser(
        prog="python -m wce_mjx.reproduce",
        description="The paper's whole experiment as ordered, resumable stages ("
                    + ", ".join(STAGES) + ") into one results folder. Run the same command "
                    "again to continue a run stopped by --time-limit or Ctrl-C.",
        epilog="Defaults per preset (on top of the preset's training config): "
               + "; ".join(f"{k}: {', '.join(f'--{a} {b}' for a, b in v['train'].items())}, "
                           f"--episodes {v['episodes']}" for k, v in EXPERIMENT.items()))
    p.add_argument("--preset", choices=sorted(train.PRESETS), default="paper",
                   help="training preset: 'paper' (default: the paper's settings, a GPU), "
                        "'smoke' (the whole pipeline on a CPU in a few minutes)")
    p.add_argument("--time-limit", type=float, default=None, metavar="MIN",
                   help="stop cleanly after MIN minutes at a stage or chunk boundary (training "
                        "may run on for one chunk past it); the same command continues")
    p.add_argument("--novel", default=str(NOVEL_SET), metavar="PATH|none",
                   help="object set of the final evaluation; it must include the training "
                        "set (default: assets/novel.json, the paper's 18 blocks and 8 novel "
                        "objects: a novel column); 'none': the training set alone")
    p.add_argument("--blocks", default=None, metavar="PATH",
                   help="object set to train on (the same as --env.objects; default the "
                        "paper's 18 blocks)")
    p.add_argument("--out", default=None,
                   help="results folder (default experiments/results/<run_name>; the run "
                        "folder is experiments/runs/<run_name>, run_name defaulting to the "
                        "preset's name)")
    cli.add_config_args(p, TrainConfig, skip=("preset",))
    cli.add_config_args(p, EvalConfig, skip=EVAL_SKIP)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    p = parser()
    args = p.parse_args(argv)
    if args.time_limit is not None and args.time_limit <= 0:
        p.error(f"--time-limit must be > 0 minutes, got {args.time_limit}")
    try:
        plan = make_plan(args)
    except (ConfigError, ValueError) as e:
        p.error(str(e))
    plan.run_dir.mkdir(parents=True, exist_ok=True)
    runs.use_compilation_cache(plan.run_dir / "jax_cache")
    print(f"run folder: {plan.run_dir}\nresults: {plan.out}", flush=True)
    try:
        return Reproduction(plan, argv).run()
    except (checkpoints.CheckpointError, train.NaNLoss, ConfigError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
