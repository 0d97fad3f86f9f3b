"""`python -m wce_mjx.reproduce` (`make reproduce`): the paper's whole experiment, resumable.

Stages (`STAGES`), in order, each writing its results into the results folder the moment it
ends (so any prefix of the run is usable on its own):

  ddpg       DDPG, one seed after another, each its own run (`wce_mjx.train.train`), with
             progress evaluations for the training curves; a seed trained to the end is
             exported at once and kept in the results folder (`seeds/seed<s>/`: its config,
             logs and parameters, small enough to commit)
  table1     DDPG, CE, DDPG-CE, DDPG-WCE over every kept seed, on every object of the
             evaluation set (default assets/novel.json: the paper's 18 blocks plus a novel
             column), shared placements, paired McNemar tests (`wce_mjx.evaluate`'s files:
             table1.md/json/csv/npz)
  ablation   WCE without each enhancement, and CE (Figs. 4, 5; `wce_mjx.ablate.write`)
  figures    Figs. 1, 2 and the training curves of every seed
  sl         the supervised baseline (`--sl_seeds`, default 1), kept like DDPG's seeds
  table1_sl  Table I again with SL's row

`--beyond DDPG-WCE-wide` adds that row (not the paper's: DDPG-WCE with evaluator.WIDE_SEARCH)
to both Table I stages; a finished results folder given it runs only the Table I stages
again, every chunk it holds read back, not computed. A stage runs again when a stage whose
results it reads (`Stage.inputs`) ran in the same command: new seeds re-run every stage.
An ensemble critic's LCB row is added by itself.

SL comes after the DDPG results because it is the baseline: a run cut short still has
DDPG-WCE's Table I and ablation.

Seeds: `--seed S --seeds N` trains seeds S .. S + N - 1, one run each (seed s of an N-seed
run and a 1-seed run with seed s get the same keys: `train.seed_keys`). A seed kept in the
results folder is never trained again, so a command stopped on one machine continues on
another from the results folder alone, and a later command with a larger `--seeds` adds
seeds; the evaluation stages then run again over all of them (`params.load_runs`). A larger
`--sl_seeds` likewise trains SL for kept seeds that lack it and runs only the SL stages again;
a smaller one than the kept SL seeds is refused (Table I would drop trained SL seeds).

Resuming: the same command run again continues where it stopped. A seed's training resumes
from its newest checkpoint (`<run>/seed<s>/`); the evaluations keep every finished chunk (of
actions and of grasps, keyed by the parameters they came from) in `<run>/reproduce/`
(`evaluate.Resumable`), so a stopped stage continues and a stage run again recomputes
nothing it holds. JAX's persistent compilation cache lives in `<run>/jax_cache/`.

`--time-limit MIN` covers the whole command: training stops after the chunk that ends past
it (with a checkpoint), an evaluation after the chunk that ends past it, and no new seed or
stage starts. Exit status: 0 finished, 130 stopped by the time limit (resumable), 1 a run or
checkpoint error, 2 bad input (reported before anything compiles).

`provenance.json` in the results folder records the command and, per stage, its wall-clock,
the XLA programs it compiled (count and seconds; persistent-cache hits apart), the card, the
date and the commit; each kept seed's `trained_on.json` says where each of its phases trained.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax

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


class Stopped(Exception):
    """The time limit passed at a stage, seed or chunk boundary; the run is resumable."""


# ----------------------------------------------------------------------------- settings


@dataclasses.dataclass(frozen=True)
class Plan:
    """Everything the command was asked for, resolved and validated before any compile.

    `train` is the experiment: its seeds `train.seed` .. `train.seed + train.seeds - 1` train
    one run each (`seed_config`), SL in the first `train.phase_seeds("sl")` of them."""

    train: TrainConfig
    eval: EvalConfig
    run_dir: Path  # experiments/runs/<name>/: seed<s>/, reproduce/, jax_cache/
    out: Path
    eval_objects: str  # the object set Table I and the ablation evaluate on
    deadline: float | None  # time.time() past which nothing new starts
    beyond: tuple[str, ...] = ()  # Table I's rows beyond the paper's asked for (--beyond)

    @property
    def seeds(self) -> list[int]:
        return [self.train.seed + i for i in range(self.train.seeds)]

    @property
    def sl_seeds(self) -> list[int]:
        return self.seeds[:self.train.phase_seeds("sl")] if self.train.train_sl else []

    def seed_config(self, s: int) -> TrainConfig:
        """The config of seed s's own run."""
        return dataclasses.replace(self.train, seed=s, seeds=1, sl_seeds=0, seed_vmap=0,
                                   train_sl=s in self.sl_seeds,
                                   run_name=f"{self.train.run_name}/seed{s}")

    def seed_dir(self, s: int) -> Path:
        return self.run_dir / f"seed{s}"

    def kept_dir(self, s: int) -> Path:
        return self.out / "seeds" / f"seed{s}"

    def settings(self) -> dict[str, Any]:
        """What a results folder must have been made with to be continued (any seed count:
        a larger --seeds adds seeds, a larger --sl_seeds SL seeds)."""
        return _settings(cli.to_dict(self.train), cli.to_dict(self.eval), self.eval_objects)

    def left_s(self) -> float | None:
        return None if self.deadline is None else self.deadline - time.time()

    def check_time(self, where: str) -> None:
        if self.deadline is not None and time.time() > self.deadline:
            raise Stopped(where)


def _settings(train_d: dict[str, Any], eval_d: dict[str, Any],
              eval_objects: str | None) -> dict[str, Any]:
    """`Plan.settings` from its parts: the seed counts left out, the object set as its path
    from assets/ (`_objects_key`), as JSON reads it back."""
    return _json({"train": {k: v for k, v in train_d.items() if k not in ("seeds", "sl_seeds")},
                  "eval": eval_d, "eval_objects": _objects_key(eval_objects)})


def _saved_settings(saved: dict[str, Any]) -> dict[str, Any]:
    """`Plan.settings` as a results folder saved them, the config fields added since at the
    values they take for an old run (`runs.config_from_dict`; EvalConfig's at defaults)."""
    return _settings(cli.to_dict(runs.config_from_dict(saved.get("train", {}))),
                     cli.to_dict(cli.from_dict(EvalConfig, saved.get("eval", {}))),
                     saved.get("eval_objects"))


def _objects_key(path: str | None) -> str | None:
    """An object set's file as its path from the project's assets/ folder (where it lies
    there), so that checkouts at other paths name the same set alike."""
    if path is None:
        return None
    parts = Path(path).parts
    if "assets" in parts:
        i = len(parts) - 1 - parts[::-1].index("assets")
        return "/".join(parts[i:])
    return path


def _json(d: dict[str, Any]) -> dict[str, Any]:
    """d as JSON reads it back (tuples as lists), to compare with a saved dict."""
    return json.loads(json.dumps(d))


def _sl_count(plan: Plan, s: int) -> int:
    """The --sl_seeds that includes seed s."""
    return plan.seeds.index(s) + 1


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
    limit_s = cli.time_limit_s(args)
    given = cli.objects(args, cli.overrides(args, TrainConfig, skip=("preset",)))
    extra = EXPERIMENT.get(args.preset, {"train": {}, "episodes": EvalConfig().episodes})
    cfg = cli.apply(train.PRESETS[args.preset](), {**extra["train"], **given})
    if not cfg.run_name:
        cfg = dataclasses.replace(cfg, run_name=args.preset)
    cfg.validate()
    ecfg = cli.apply(EvalConfig(episodes=extra["episodes"]),
                     cli.overrides(args, EvalConfig, skip=evaluate.EVAL_SKIP))
    ecfg.validate()
    beyond = tuple(dict.fromkeys(a for a in args.beyond.split(",") if a))
    bad = [a for a in beyond if a not in BEYOND]
    if bad:
        raise ConfigError(f"--beyond: unknown {bad}; known: {list(BEYOND)} (an ensemble "
                          f"critic's {evaluate.LCB} is added by itself)")
    train_set = blocks.load(cfg.env.objects)
    if args.novel == "none":
        eval_objects = cfg.env.objects
    else:
        eval_objects = args.novel
        _check_superset(train_set, blocks.load(eval_objects))
    run_dir = runs.RUNS / cfg.run_name
    out = Path(args.out) if args.out else runs.RESULTS / cfg.run_name
    if (run_dir / "config.json").exists():
        raise ConfigError(f"{run_dir} is one run for all seeds (an earlier layout); this "
                          f"command trains a run per seed: pass --run_name NEW")
    plan = Plan(cfg, ecfg, run_dir, out, str(eval_objects),
                None if limit_s is None else time.time() + limit_s, beyond)
    for s in plan.seeds:
        for folder in (plan.seed_dir(s), plan.kept_dir(s)):
            if (folder / "config.json").exists():
                saved = _json(cli.to_dict(runs.load_config(folder)))  # fields added since
                if saved.get("train_sl") and s not in plan.sl_seeds:
                    raise ConfigError(f"sl_seeds: {folder} has trained SL, but --sl_seeds "
                                      f"{args.sl_seeds} leaves seed {s} out; pass --sl_seeds "
                                      f"{_sl_count(plan, s)} or more (or --run_name NEW)")
                given = cli.to_dict(plan.seed_config(s))
                given["train_sl"] = saved.get("train_sl")  # a larger --sl_seeds adds SL
                diff = _diff(saved, _json(given))
                if diff:
                    raise ConfigError(f"{folder} was made with other settings: "
                                      f"{'; '.join(diff[:5])}. Run the command it was made "
                                      f"with, or pass --run_name NEW (and --out NEW)")
    manifest = out / "reproduce.json"
    if manifest.exists():
        saved = _saved_settings(json.loads(manifest.read_text()).get("settings", {}))
        diff = _diff(saved, plan.settings())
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

    def status(self, stage: str) -> str | None:
        return self.data["stages"].get(stage, {}).get("status")

    def record(self, stage: str, status: str, wall_s: float, compiles: dict[str, Any],
               **extra: Any) -> None:
        entry = self.data["stages"].setdefault(stage, {"calls": []})
        call = {"status": status, "wall_s": round(wall_s, 2), "compiles": compiles,
                **runs.provenance(), **extra}
        entry["calls"].append(call)
        entry.update(status=status, wall_s=round(sum(c["wall_s"] for c in entry["calls"]), 2),
                     **{k: call[k] for k in ("card", "date", "commit")}, **extra)
        self.path.write_text(json.dumps(self.data, indent=2))


# ----------------------------------------------------------------------------- seeds


def kept_step(folder: Path, phase: str) -> int | None:
    """The iteration of `phase`'s exported parameters in a (kept) run folder, or None."""
    return checkpoints.latest_step(folder / runs.EXPORT / phase)


def restore_kept(kept: Path, run_dir: Path) -> None:
    """A run folder rebuilt from a kept seed (on a machine that does not have it)."""
    if (run_dir / "config.json").exists() or not (kept / "config.json").exists():
        return
    runs.copy_run(kept, run_dir)


def _mark_trains(run_dir: Path, phase: str) -> None:
    """A seed's run that gains SL later (a larger --sl_seeds) says so in its config.json, so
    that loading it (`params.seed_ids`) finds its SL parameters."""
    path = run_dir / "config.json"
    if phase == "sl" and path.exists():
        saved = json.loads(path.read_text())
        if not saved.get("train_sl"):
            path.write_text(json.dumps({**saved, "train_sl": True}, indent=2))


# ----------------------------------------------------------------------------- stages


@dataclasses.dataclass(frozen=True)
class Stage:
    """One stage: its function (Reproduction -> extra provenance), the results-folder files
    it leaves (a stage is done when its provenance says so and they exist), the stages whose
    results it reads or rewrites (it runs again when one of them ran in the same command),
    and whether it belongs to SL (skipped without train_sl)."""

    name: str
    run: Callable[[Reproduction], dict[str, Any]]
    outputs: tuple[str, ...]
    inputs: tuple[str, ...] = ()
    sl: bool = False


class Reproduction:
    """The stages of one command over one plan."""

    def __init__(self, plan: Plan, argv: list[str]):
        self.plan = plan
        self.prov = Provenance(plan.out, plan, argv)
        self._evaluation: evaluate.Resumable | None = None

    def log(self, msg: str) -> None:
        left = self.plan.left_s()
        budget = "" if left is None else f" [{max(left, 0) / 60:.1f} min left]"
        print(f"[reproduce] {msg}{budget}", flush=True)

    def evaluation(self) -> evaluate.Resumable:
        """The evaluation of the kept seeds every evaluation stage shares (built on first
        use; its chunks in `<run>/reproduce/chunks.npz`, stopped by the plan's deadline)."""
        if self._evaluation is None:
            plan = self.plan
            self._evaluation = evaluate.Resumable(
                tuple(plan.kept_dir(s) for s in plan.seeds), plan.eval_objects, plan.eval,
                plan.run_dir / "reproduce" / "chunks.npz",
                lambda where: plan.check_time(f"before {where}"), self.log)
        return self._evaluation

    def done(self, stage: Stage) -> bool:
        """Finished before, over the seeds the plan has now, with its results still in the
        results folder."""
        entry = self.prov.data["stages"].get(stage.name, {})
        return (entry.get("status") == "skipped"
                or (entry.get("status") == "done" and entry.get("seeds") == self.plan.seeds
                    and (not stage.sl or _sl_seeds_of(entry) == self.plan.sl_seeds)
                    and (stage.name not in TABLE1_STAGES
                         or set(self.plan.beyond) <= set(entry.get("approaches", [])))
                    and all((self.plan.out / f).exists() for f in stage.outputs)))

    def run(self) -> int:
        ran: set[str] = set()  # a stage runs again after a stage it reads ran (its inputs
        for stage in STAGES:  # may have changed; evaluations then find their chunks stored)
            if not ran & set(stage.inputs) and self.done(stage):
                self.log(f"{stage.name}: done before")
                continue
            ran.add(stage.name)
            if stage.sl and not self.plan.train.train_sl:
                self.prov.record(stage.name, "skipped", 0.0, {}, why="train_sl false")
                continue
            t0 = time.time()
            counter = runs.CompileCounter()
            try:
                with counter:
                    self.plan.check_time(f"before stage {stage.name}")
                    self.log(f"{stage.name}: starting")
                    extra = stage.run(self) or {}
            except Stopped as e:
                self.prov.record(stage.name, "stopped", time.time() - t0, counter.summary(),
                                 stopped=str(e))
                self.log(f"time limit reached ({e}); the same command continues from here")
                return STOPPED
            self.prov.record(stage.name, "done", time.time() - t0, counter.summary(),
                             **{**extra, "seeds": self.plan.seeds})
            self.log(f"{stage.name}: done in {time.time() - t0:.1f} s "
                     f"({counter.count} compiles, {counter.seconds:.1f} s)")
        self.log(f"finished: {self.plan.out}")
        return 0

    # ------------------------------------------------------------------ training
    def _train(self, phase: str, seeds: list[int]) -> dict[str, Any]:
        """Train `phase` of each seed not kept yet, one run after another; keep each seed
        the moment its phase ends."""
        total = params.iterations(self.plan.train, phase)
        out: dict[str, Any] = {}
        for i, s in enumerate(seeds):
            kept, run_dir = self.plan.kept_dir(s), self.plan.seed_dir(s)
            if kept_step(kept, phase) == total:
                out[f"seed{s}"] = "kept before"
                continue
            self.plan.check_time(f"before {phase} of seed {s}")
            self.log(f"{phase}: seed {s} ({i + 1}/{len(seeds)})")
            restore_kept(kept, run_dir)
            _mark_trains(run_dir, phase)
            summary = train.train(self.plan.seed_config(s), run_dir,
                                  time_limit_s=self.plan.left_s(), only=(phase,))
            if summary.get("stopped"):
                raise Stopped(f"{phase} of seed {s} reached the time limit at a chunk boundary")
            params.export(run_dir)
            where = (json.loads((run_dir / "trained_on.json").read_text())
                     if (run_dir / "trained_on.json").exists() else {})
            where[phase] = runs.provenance()
            (run_dir / "trained_on.json").write_text(json.dumps(where, indent=2))
            runs.copy_run(run_dir, kept)
            s_sum = summary["phases"][phase]
            out[f"seed{s}"] = {"iteration": s_sum["iteration"],
                               "total_wall_s": s_sum["total_wall_s"]}
        self._write_run_files()
        if self._evaluation is not None:  # new parameters, the same compiled programs
            self._evaluation.reload()
        return out

    def _write_run_files(self) -> None:
        """config.json (the experiment's) and metrics.jsonl (every kept seed's lines) at the
        top of the results folder, for readers of one run's files (lab.compare, lab.reach)."""
        out = self.plan.out
        (out / "config.json").write_text(json.dumps(cli.to_dict(self.plan.train), indent=2))
        lines = [line for s in self.plan.seeds
                 if (self.plan.kept_dir(s) / "metrics.jsonl").exists()
                 for line in (self.plan.kept_dir(s) / "metrics.jsonl").read_text().splitlines()
                 if line]
        (out / "metrics.jsonl").write_text("".join(x + "\n" for x in lines))

    def stage_ddpg(self) -> dict[str, Any]:
        return self._train("ddpg", self.plan.seeds)

    def stage_sl(self) -> dict[str, Any]:
        return {**self._train("sl", self.plan.sl_seeds), "sl_seeds": self.plan.sl_seeds}

    # ------------------------------------------------------------------ evaluation
    def _table1(self, names: tuple[str, ...]) -> dict[str, Any]:
        t0, ev = time.time(), self.evaluation()
        rewards = ev.run(names, "table1")
        summary = stats.summarise(rewards, objects=ev.env.objects)
        meta = ev.meta(time.time() - t0)
        md = report.table1_markdown(summary, meta)
        report.write_results(self.plan.out, "table1", summary, meta, md, rewards)
        print(md, flush=True)
        return {"approaches": list(names), "episodes": int(len(ev.episodes.block_ids)),
                "evaluated_seeds": meta["seed_ids"], "sl_seeds": meta["sl_seed_ids"]}

    def _rows(self) -> tuple[str, ...]:
        """Table I's rows: the paper's, LCB for an ensemble, then --beyond's."""
        return tuple(dict.fromkeys(evaluate.table_approaches(self.evaluation().nets)
                                   + self.plan.beyond))

    def stage_table1(self) -> dict[str, Any]:
        return self._table1(tuple(a for a in self._rows() if a != "SL"))

    def stage_table1_sl(self) -> dict[str, Any]:
        figures.training_curves(self.evaluation().run_dirs, self.plan.out / "training_curves.png")
        return self._table1(self._rows())

    def stage_ablation(self) -> dict[str, Any]:
        t0, ev = time.time(), self.evaluation()
        before = ev.computed
        rewards = ev.run(ablate.VARIANTS, "ablation")
        md, written = ablate.write(self.plan.out, rewards, ev.env.objects, self.plan.eval,
                                   ev.meta(time.time() - t0))
        print(md, flush=True)
        return {"figures": written, "chunks_computed": ev.computed - before}

    def stage_figures(self) -> dict[str, Any]:
        ev = self.evaluation()
        out = self.plan.out
        critic0 = jax.tree_util.tree_map(lambda x: x[0], ev.params["critic"])
        info = {"fig1": figures.fig1(ev.env, ev.nets, critic0, out / "fig1_q_map.png"),
                "fig2": figures.fig2(out / "fig2_ce_vs_wce.png"),
                "curves": figures.training_curves(ev.run_dirs, out / "training_curves.png")}
        (out / "figures.json").write_text(json.dumps(info, indent=2))
        return {}


def _sl_seeds_of(entry: dict[str, Any]) -> list[int]:
    """The SL seeds a stage's provenance entry covered (an sl entry from before it recorded
    them names each seed it trained or found kept)."""
    if "sl_seeds" in entry:
        return list(entry["sl_seeds"])
    return [int(k[4:]) for k in entry if k.startswith("seed") and k[4:].isdigit()]


STAGES = (
    Stage("ddpg", Reproduction.stage_ddpg, ("metrics.jsonl",)),
    Stage("table1", Reproduction.stage_table1, ("table1.json", "table1_outcomes.npz"),
          ("ddpg",)),
    Stage("ablation", Reproduction.stage_ablation, ("ablation.json", "ablation_outcomes.npz"),
          ("ddpg",)),
    Stage("figures", Reproduction.stage_figures, ("figures.json",), ("ddpg",)),
    Stage("sl", Reproduction.stage_sl, ("metrics.jsonl",), ("ddpg",), sl=True),
    Stage("table1_sl", Reproduction.stage_table1_sl, ("table1.json",),
          ("ddpg", "table1", "sl"), sl=True),  # table1: it rewrites table1's files
)
STAGE_NAMES = tuple(s.name for s in STAGES)
TABLE1_STAGES = ("table1", "table1_sl")
BEYOND = (evaluate.WIDE,)  # --beyond's choices


# ----------------------------------------------------------------------------- command line


def command() -> cli.Command:
    cmd = cli.Command(
        prog="python -m wce_mjx.reproduce",
        description="The paper's whole experiment as ordered, resumable stages ("
                    + ", ".join(STAGE_NAMES) + ") into one results folder, one run per seed. "
                    "Run the same command again to continue a run stopped by --time-limit or "
                    "Ctrl-C; a larger --seeds adds seeds, a larger --sl_seeds SL seeds.",
        epilog="Defaults per preset (on top of the preset's training config): "
               + "; ".join(f"{k}: {', '.join(f'--{a} {b}' for a, b in v['train'].items())}, "
                           f"--episodes {v['episodes']}" for k, v in EXPERIMENT.items()))
    cmd.add("--preset", choices=sorted(train.PRESETS), default="paper",
            help="training preset: 'paper' (default: the paper's settings, a GPU), 'cpu' "
                 "(the CPU learning check's scale), 'smoke' (the whole pipeline on a CPU in a "
                 "few minutes)")
    cmd.add_time_limit("stop cleanly after MIN minutes at a stage, seed or chunk boundary "
                       "(training may run on for one chunk past it); the same command "
                       "continues")
    cmd.add("--novel", default=str(NOVEL_SET), metavar="PATH|none",
            help="object set of the final evaluation; it must include the training set "
                 "(default: assets/novel.json, the paper's 18 blocks and 8 novel objects: a "
                 "novel column); 'none': the training set alone")
    wide = evaluator.WIDE_SEARCH
    cmd.add("--beyond", default="", metavar="ROWS",
            help=f"comma-separated rows beyond the paper's to add to Table I: {evaluate.WIDE} "
                 f"(DDPG-WCE's search with {wide['iterations']} iterations of "
                 f"{wide['population']} samples from an initial variance of "
                 f"{wide['init_var']}); default none. A finished folder given a row it lacks "
                 f"runs only the Table I stages again, its other rows read from the stored chunks")
    cmd.add_blocks("object set to train on (the same as --env.objects; default the paper's "
                   "18 blocks)")
    cmd.add_out("results folder (default experiments/results/<run_name>; the run folders "
                "are experiments/runs/<run_name>/seed<s>, run_name defaulting to the "
                "preset's name)")
    cmd.add_configs(TrainConfig, skip=("preset",))
    cmd.add_configs(EvalConfig, skip=evaluate.EVAL_SKIP)
    return cmd


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)

    def body(args: argparse.Namespace) -> int:
        plan = make_plan(args)
        plan.run_dir.mkdir(parents=True, exist_ok=True)
        runs.use_compilation_cache(plan.run_dir / "jax_cache")
        print(f"run folders: {plan.run_dir}/seed<s>\nresults: {plan.out}", flush=True)
        return Reproduction(plan, argv).run()

    return command().run(body, argv, failures=(train.NaNLoss,))


if __name__ == "__main__":
    sys.exit(main())
