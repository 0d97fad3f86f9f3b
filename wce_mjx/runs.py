"""Run folders and what is saved in them: where runs and results live, a run's config, its
logs (metrics.jsonl, TensorBoard, segments.jsonl), and the provenance (card, date, commit)
stamped on every result.

A run folder `experiments/runs/<name>/` holds:
  config.json        the resolved TrainConfig (resume reads it back)
  metrics.jsonl      one line per chunk and seed: losses, Q, exploration success, eps, sigma, beta,
                     wall_s (seconds since the phase started, compile included); phase "eval"
                     lines hold the progress evaluations
  tb/                TensorBoard scalars (one writer per phase and seed)
  checkpoints/ddpg/  Orbax checkpoints of the whole DDPG state (every checkpoint_every, at the
  checkpoints/sl/    end, on Ctrl-C); written atomically, so `kill -9` never leaves a bad one
  export/            the final parameters alone (`python -m wce_mjx.train --export`)
  summary.json       written at the end: iterations, wall-clock per phase, final metrics
  segments.jsonl     one line per (re)started phase: iterations from -> to, init_s, wall_s;
                     summary's total_wall_s per phase sums them
"""

from __future__ import annotations

import copy
import datetime
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import jax
import numpy as np

from wce_mjx import cli
from wce_mjx.config import CameraConfig, ConfigError, TrainConfig

ROOT = Path(__file__).resolve().parents[1]
RUNS = ROOT / "experiments" / "runs"
RESULTS = ROOT / "experiments" / "results"
EXPORT = "export"  # run-folder subfolder with the final parameters alone (no replay, no optimiser)


# ----------------------------------------------------------------------------- config


# Fields added with a default other than what runs written before them did: such a run
# resumes (and is evaluated) with the behaviour it was trained with, not the new default.
PRE_FIELD_BEHAVIOUR = {"ddpg": {"actor_objective": "logit", "actor_preact_l2": 0.0,
                                "actor_shift_m": 0.0},
                       "net": {"critic": "paper", "actor": "paper"}}


def _px_to_m(px: float, cam: CameraConfig) -> float:
    return px * cam.pixel_m


# Fields renamed with a change of unit: old name -> (new name, old value -> new value given
# the saved config's camera). The shifts were whole pixels before they were metres.
RENAMED = {"ddpg": {"actor_shift_px": ("actor_shift_m", _px_to_m),
                    "critic_shift_px": ("critic_shift_m", _px_to_m)}}


def load_config(run_dir: Path) -> TrainConfig:
    """The validated TrainConfig of a run folder (ConfigError if missing or invalid)."""
    path = run_dir / "config.json"
    if not path.exists():
        raise ConfigError(f"--resume: {run_dir} is not a run folder (no config.json)")
    return config_from_dict(json.loads(path.read_text()))


def config_from_dict(data: dict[str, Any]) -> TrainConfig:
    """The validated TrainConfig of a saved config dict, written by this or an earlier
    version: renamed fields converted, fields it lacks at the value they had before they
    existed (`PRE_FIELD_BEHAVIOUR`) or else at their default (ConfigError if invalid)."""
    data = copy.deepcopy(data)
    cam = cli.from_dict(CameraConfig, data.get("env", {}).get("camera", {}))
    for section, fields in RENAMED.items():
        saved = data.get(section, {})
        for old, (new, convert) in fields.items():
            if old in saved:
                saved.setdefault(new, convert(saved.pop(old), cam))
    for section, fields in PRE_FIELD_BEHAVIOUR.items():  # written before the field existed
        for field, value in fields.items():
            data.setdefault(section, {}).setdefault(field, value)
    cfg = cli.from_dict(TrainConfig, data)
    cfg.validate()
    return cfg


def resolve_run(name: str) -> Path:
    """A run folder from a name under experiments/runs/, a path, or 'latest'."""
    if name == "latest":
        runs = sorted((p for p in RUNS.glob("*") if (p / "config.json").exists()),
                      key=lambda p: p.stat().st_mtime)
        if not runs:
            raise ConfigError(f"no runs under {RUNS}")
        return runs[-1]
    p = Path(name)
    for cand in (p, RUNS / name):
        if (cand / "config.json").exists():
            return cand
    raise ConfigError(f"run folder {name!r} not found (looked in . and {RUNS})")


def resolve_runs(spec: str) -> tuple[Path, ...]:
    """Run folders from a comma-separated list of what `resolve_run` takes (seeds of one
    experiment trained in separate runs: `params.load_runs`)."""
    names = [n.strip() for n in spec.split(",") if n.strip()]
    if not names:
        raise ConfigError("--run: no run folder named")
    dirs = tuple(resolve_run(n) for n in names)
    twice = sorted({d.name for d in dirs if dirs.count(d) > 1})
    if twice:
        raise ConfigError(f"--run: {', '.join(twice)} named twice")
    return dirs


# What a run folder keeps without its training state: config, logs and exported parameters
# (checkpoints and TensorBoard files left out); small enough to commit or move.
KEPT = ("config.json", "metrics.jsonl", "segments.jsonl", "summary.json", "trained_on.json",
        EXPORT)


def copy_run(src: Path, dst: Path) -> Path:
    """Copy the KEPT files of run folder `src` to `dst` (replacing what `dst` had of them);
    `dst` is then a run folder whose parameters load from its export (`params.load`)."""
    dst.mkdir(parents=True, exist_ok=True)
    for name in KEPT:
        a, b = src / name, dst / name
        if a.is_dir():
            shutil.rmtree(b, ignore_errors=True)
            shutil.copytree(a, b)
        elif a.exists():
            shutil.copy(a, b)
    return dst


def runs_name(run_dirs: tuple[Path, ...]) -> str:
    """The name of an evaluation of these runs: the run's own, or the names joined by '+'."""
    return "+".join(d.name for d in run_dirs)


# ----------------------------------------------------------------------------- logs


class Logger:
    """metrics.jsonl + TensorBoard. On resume, drops lines past the restored iteration."""

    def __init__(self, run_dir: Path):
        self.run_dir = run_dir
        self.path = run_dir / "metrics.jsonl"
        self._tb: dict[str, Any] = {}
        try:  # checked here, before any compile: a missing writer must not end a run mid-way
            from tensorboardX import SummaryWriter
            self._summary_writer = SummaryWriter
        except ImportError:
            self._summary_writer = None
            print("warning: tensorboardX is not installed; TensorBoard scalars are not written "
                  "(metrics.jsonl has every value)", file=sys.stderr)

    def truncate(self, phase: str, iteration: int) -> None:
        if not self.path.exists():
            return
        keep = []
        for line in self.path.read_text().splitlines():
            rec = json.loads(line)
            mine = rec["phase"] == phase or (phase == "ddpg" and rec["phase"] == "eval")
            if not mine or rec["iteration"] <= iteration:
                keep.append(line)
        self.path.write_text("".join(k + "\n" for k in keep))

    def writer(self, phase: str, seed: int, purge_step: int | None = None):
        """The TensorBoard writer of one phase and seed, or None without tensorboardX."""
        if self._summary_writer is None:
            return None
        name = f"{phase}_seed{seed}"
        if name not in self._tb:
            self._tb[name] = self._summary_writer(str(self.run_dir / "tb" / name),
                                                  purge_step=purge_step)
        return self._tb[name]

    def log(self, phase: str, iteration: int, seeds: list[int],
            metrics: dict[str, np.ndarray]) -> None:
        with self.path.open("a") as f:
            for i, s in enumerate(seeds):
                rec = {"phase": phase, "iteration": iteration, "seed": s,
                       **{k: float(v[i]) for k, v in metrics.items()}}
                f.write(json.dumps(rec) + "\n")
                w = self.writer(phase, s)
                for k, v in (metrics.items() if w is not None else ()):
                    w.add_scalar(f"{phase}/{k}", float(v[i]), iteration)

    def close(self) -> None:
        for w in self._tb.values():
            w.close()


def record_segment(run_dir: Path, phase: str, s: dict[str, Any]) -> float:
    """Append one run_phase segment (iterations start -> end, init_s, wall_s) to
    segments.jsonl and return the phase's total seconds over all its segments so far: a run
    stopped and resumed (even on another machine) still reports its whole wall-clock. A
    segment that did nothing (the phase was already done) is not written."""
    path = run_dir / "segments.jsonl"
    if s["iteration"] > s["start_iteration"] or s["init_s"] > 0:
        with path.open("a") as f:
            f.write(json.dumps({"phase": phase, "start_iteration": s["start_iteration"],
                                "iteration": s["iteration"], "init_s": s["init_s"],
                                "wall_s": s["wall_s"],
                                "date": time.strftime("%Y-%m-%dT%H:%M:%S")}) + "\n")
    rows = [json.loads(x) for x in path.read_text().splitlines()] if path.exists() else []
    return float(sum(r["init_s"] + r["wall_s"] for r in rows if r["phase"] == phase))


# ----------------------------------------------------------------------------- results


def commit() -> str:
    """The repo's commit: $WCE_COMMIT (for a copy of the repository without .git) or git."""
    if os.environ.get("WCE_COMMIT"):
        return os.environ["WCE_COMMIT"]
    try:
        out = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=ROOT,
                             capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                               capture_output=True, text=True, check=True).stdout.strip()
        return out + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def card() -> str:
    """The accelerator JAX runs on (e.g. 'NVIDIA H100 80GB HBM3'), or the CPU and its cores."""
    d = jax.devices()[0]
    if d.platform == "cpu":
        return f"CPU {platform.processor() or platform.machine()} x{os.cpu_count()} cores"
    return f"{d.device_kind} x{jax.device_count()}"


# ----------------------------------------------------------------------------- compiles

_BACKEND_COMPILE = "/jax/core/compile/backend_compile_duration"  # a compile or a cache read
_CACHE_HIT = "/jax/compilation_cache/cache_hits"
_COMPILES: dict[str, Any] = {"count": 0, "seconds": 0.0, "cache_hits": 0, "by_name": {}}
_LISTENING: list[bool] = []


def _on_duration(event: str, duration: float, **kwargs: Any) -> None:
    if event == _BACKEND_COMPILE:
        _COMPILES["count"] += 1
        _COMPILES["seconds"] += duration
        name = str(kwargs.get("fun_name", "?"))
        n, s = _COMPILES["by_name"].get(name, (0, 0.0))
        _COMPILES["by_name"][name] = (n + 1, s + duration)


def _on_event(event: str, **kwargs: Any) -> None:
    if event == _CACHE_HIT:
        _COMPILES["cache_hits"] += 1


class CompileCounter:
    """Counts the XLA programs compiled inside a `with` block (JAX's monitoring events):
    `count`, `seconds` (backend compile time; a persistent-cache hit counts as a program
    loaded, with its read time), `cache_hits`, and per jitted function name."""

    def __enter__(self) -> CompileCounter:
        if not _LISTENING:
            jax.monitoring.register_event_duration_secs_listener(_on_duration)
            jax.monitoring.register_event_listener(_on_event)
            _LISTENING.append(True)
        self._start = (_COMPILES["count"], _COMPILES["seconds"], _COMPILES["cache_hits"],
                       dict(_COMPILES["by_name"]))
        self.count, self.seconds, self.cache_hits, self.by_name = 0, 0.0, 0, {}
        return self

    def __exit__(self, *exc: Any) -> None:
        c0, s0, h0, names0 = self._start
        self.count = _COMPILES["count"] - c0
        self.seconds = _COMPILES["seconds"] - s0
        self.cache_hits = _COMPILES["cache_hits"] - h0
        for name, (n, s) in _COMPILES["by_name"].items():
            n0, t0 = names0.get(name, (0, 0.0))
            if n > n0:
                self.by_name[name] = (n - n0, s - t0)

    def summary(self, top: int = 8) -> dict[str, Any]:
        """JSON-able: count, seconds, cache_hits and the `top` functions by compile time."""
        ranked = sorted(self.by_name.items(), key=lambda kv: -kv[1][1])[:top]
        return {"count": self.count, "seconds": round(self.seconds, 2),
                "cache_hits": self.cache_hits,
                "top": [{"fun": k, "count": n, "seconds": round(s, 2)} for k, (n, s) in ranked]}


def use_compilation_cache(path: Path) -> None:
    """JAX's persistent compilation cache in `path`, unless one is configured already
    (JAX_COMPILATION_CACHE_DIR): a resumed command loads the programs an earlier one compiled
    instead of compiling them again. Call before anything compiles."""
    if jax.config.jax_compilation_cache_dir:
        return
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def provenance() -> dict[str, Any]:
    return {
        "card": card(),
        "date": datetime.date.today().isoformat(),
        "commit": commit(),
        "jax": jax.__version__,
        "host_cpus": os.cpu_count(),
    }
