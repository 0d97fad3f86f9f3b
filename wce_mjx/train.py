"""`python -m wce_mjx.train` (`make train`): DDPG for all seeds in one program, then SL.

`build` turns a TrainConfig into compiled, seed-vmapped phases; `run_phase` is the host loop
(progress bar, logs, checkpoints, Ctrl-C, time limit); `train` runs every phase in a run folder
(`wce_mjx.runs` says what it holds). Evaluation during training is a callback, `progress_fn`
(by default `wce_mjx.evaluator.progress_evaluator`), not part of the training program.

The host loop only draws the progress bar, logs and saves: each chunk of `chunk` iterations is
one compiled call (`jit(vmap(lax.scan(...)))` over seeds). A resumed run continues from the
newest checkpoint and ends with the same parameters as a run never stopped (same seeds,
same device), because the whole state, PRNG keys and replay included, is checkpointed at
chunk boundaries and every chunk is the same compiled function.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import functools
import json
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from wce_mjx import checkpoints, cli, ddpg, evaluator, params, sharding, sl
from wce_mjx.config import (
    CameraConfig,
    ConfigError,
    DDPGConfig,
    EnvConfig,
    NetworkConfig,
    SLConfig,
    TrainConfig,
)
from wce_mjx.env import GraspEnv
from wce_mjx.networks import Networks
from wce_mjx.runs import RUNS, Logger, load_config, record_segment, resolve_run
from wce_mjx.task import GraspTask


def _smoke() -> TrainConfig:
    """Small images and batches: the whole pipeline on a laptop CPU in a few minutes, its
    grasps in C MuJoCo (`impl="native"`: a CPU's fastest physics, tests/test_physics_native.py
    checks it against MJX; the paper preset keeps MJX)."""
    return TrainConfig(
        preset="smoke", seeds=1, chunk=32, checkpoint_every=64, eval_every=64, eval_episodes=1,
        env=EnvConfig(impl="native", camera=CameraConfig(image_size=32)),
        net=NetworkConfig(crop_px=12),  # the 32 px image's own resolution over 24 cm
        ddpg=DDPGConfig(iterations=128, batch_size=32, buffer_size=128, prefill=32, num_envs=8,
                        per_beta_iters=64, eps_iters=64, sigma_iters=64),
        sl=SLConfig(iterations=64, batch_size=32))


def _cpu() -> TrainConfig:
    """The paper's run scaled down to 2 CPU cores (about 6 minutes of DDPG): the 30 x 30 cm
    workspace, 32 x 32 RGB-D at a 24 degree field of view (the workspace fills the image as
    at 128 px and 40 degrees), glimpse crops of 16 px (the image's own resolution over
    24 cm), MJX's solver given the 16 deepest contacts per world (the same outcome as all 72
    candidates on 99.5% of 1,854 grasps, 1.4-2.3x faster on a CPU:
    experiments/results/contact-limit-cpu/), batch
    32, replay 1,024 prefilled with 512, 32 worlds, eps / sigma / beta schedules
    over 1,280 iterations, 3,200 iterations; progress evaluations every 1,600 iterations with
    the critic's ROC AUC on 1,000 uniform random grasps, simulated in C MuJoCo (training
    stays in MJX); no SL. The learning check (experiments/learning_check.py;
    tests/test_learning.py) starts from it."""
    return TrainConfig(
        preset="cpu", seeds=1, chunk=320, checkpoint_every=1600, train_sl=False,
        eval_every=1600, eval_episodes=20, eval_auc_grasps=1000, eval_physics="native",
        env=EnvConfig(max_contact_points=16, camera=CameraConfig(image_size=32, fovy_deg=24.0)),
        net=NetworkConfig(crop_px=16),
        ddpg=DDPGConfig(iterations=3200, batch_size=32, buffer_size=1024, prefill=512,
                        num_envs=32, per_beta_iters=1280, eps_iters=1280, sigma_iters=1280),
        sl=SLConfig(iterations=320, batch_size=32))


PRESETS: dict[str, Callable[[], TrainConfig]] = {"paper": TrainConfig, "smoke": _smoke,
                                                 "cpu": _cpu}


# ----------------------------------------------------------------------------- building


@dataclasses.dataclass
class Phase:
    """One training phase (DDPG or SL) as compiled, seed-vmapped pieces."""

    name: str
    iterations: int
    init: Callable[[jax.Array], Any]  # keys [S, 2] -> state (leading seed axis)
    chunk: Callable[[Any], tuple[Any, dict[str, jax.Array]]]  # state -> (state, metrics)
    loss_keys: tuple[str, ...]
    progress: Callable[[Any], dict[str, np.ndarray]] | None = None  # state -> rates [S]


def over_seeds(fn: Callable[[Any], Any], seeds: int, seed_vmap: int) -> Callable[[Any], Any]:
    """fn on one seed's pytree -> fn on pytrees with a leading seed axis [S, ...]: vmapped
    over all S seeds (seed_vmap 0 or >= S), else seed_vmap seeds at a time, one group after
    another (lax.map), in one program."""
    if seed_vmap == 0 or seed_vmap >= seeds:
        return jax.vmap(fn)
    return lambda xs: jax.lax.map(fn, xs, batch_size=seed_vmap)


def ddpg_chunk(trainer: Any, rounds: int, seeds: int, seed_vmap: int
               ) -> Callable[[Any], tuple[Any, dict[str, jax.Array]]]:
    """The DDPG chunk over states with a leading seed axis: `rounds` rounds, each collecting
    for all seeds at once (one batched simulation), then the updates, vmapped over all seeds
    (seed_vmap 0 or >= S) or seed_vmap seeds at a time, one group after another (lax.map).
    Metrics: [S, rounds]."""
    if seed_vmap == 0 or seed_vmap >= seeds:
        return jax.vmap(lambda s: trainer.chunk(s, rounds))

    def body(s: Any, _: Any) -> tuple[Any, dict[str, jax.Array]]:
        s, k_update, collected = jax.vmap(trainer.collect_round)(s)
        s, updated = jax.lax.map(lambda a: trainer.update_round(*a), (s, k_update),
                                 batch_size=seed_vmap)
        return s, {**updated, **collected}

    def chunk(states: Any) -> tuple[Any, dict[str, jax.Array]]:
        states, m = jax.lax.scan(body, states, None, length=rounds)
        return states, jax.tree_util.tree_map(lambda x: jnp.moveaxis(x, 0, 1), m)

    return chunk


ProgressFn = Callable[[TrainConfig, GraspEnv, Networks], Callable[[Any], dict[str, np.ndarray]]]


def program_config(cfg: TrainConfig) -> TrainConfig:
    """cfg with the fields that name a run or schedule its saving (preset, seed, run_name,
    checkpoint_every), not its programs, set to their defaults: runs that differ only in them
    (the seeds of `wce_mjx.reproduce`, each trained in a run of its own; a renamed run) share
    one set of compiled programs in a process. The seeds' keys are the programs' inputs."""
    d = TrainConfig()
    return dataclasses.replace(cfg, preset=d.preset, seed=d.seed, run_name=d.run_name,
                               checkpoint_every=d.checkpoint_every)


def build(cfg: TrainConfig) -> tuple[GraspEnv, Networks, list[Phase]]:
    """Env, networks and the phases of a validated config, without a progress evaluator
    (nothing is compiled here). The phases are cached per `program_config` and phase, so a
    resumed run, another seed's run or an SL-only run in the same process reuses the
    compiled init and chunk programs."""
    key = program_config(cfg)
    env, nets = _world(key.env, key.net)
    # each phase's key holds only what its programs read
    phases = [_ddpg_phase(dataclasses.replace(key, train_sl=True, sl_seeds=0,
                                              sl=SLConfig()))]
    if cfg.train_sl:
        phases.append(_sl_phase(dataclasses.replace(key, train_sl=True, ddpg=DDPGConfig(),
                                                    sl_seeds=0, seeds=cfg.phase_seeds("sl"))))
    return env, nets, phases


@functools.lru_cache(maxsize=8)
def _world(env_cfg: EnvConfig, net_cfg: NetworkConfig) -> tuple[GraspEnv, Networks]:
    env = GraspEnv(env_cfg)
    return env, params.networks(TrainConfig(env=env_cfg, net=net_cfg))


@functools.lru_cache(maxsize=8)
def _ddpg_phase(cfg: TrainConfig) -> Phase:
    env, nets = _world(cfg.env, cfg.net)
    trainer = ddpg.make_trainer(cfg.ddpg, nets, GraspTask(env))
    rounds = cfg.chunk // cfg.ddpg.num_envs
    return Phase("ddpg", cfg.ddpg.iterations, jax.jit(jax.vmap(trainer.init)),
                 jax.jit(ddpg_chunk(trainer, rounds, cfg.seeds, cfg.seed_vmap),
                         donate_argnums=0),
                 ("critic_loss", "actor_loss"))


@functools.lru_cache(maxsize=8)
def _sl_phase(cfg: TrainConfig) -> Phase:
    env, nets = _world(cfg.env, cfg.net)
    sl_trainer = sl.make_sl_trainer(cfg.sl, nets, env)
    seeds = functools.partial(over_seeds, seeds=cfg.seeds, seed_vmap=cfg.seed_vmap)
    return Phase("sl", cfg.sl.iterations, jax.jit(seeds(sl_trainer.init)),
                 jax.jit(seeds(lambda s: sl_trainer.chunk(s, cfg.chunk)), donate_argnums=0),
                 ("sl_loss",))


def seed_keys(cfg: TrainConfig, phase: str) -> jax.Array:
    """Keys [S, 2] (S = the phase's seeds): seed s of an S-seed run gets the key a 1-seed
    run with seed s gets."""
    salt = {"ddpg": 0, "sl": 1}[phase]
    return jnp.stack([jax.random.fold_in(jax.random.PRNGKey(cfg.seed + i), salt)
                      for i in range(cfg.phase_seeds(phase))])


# ----------------------------------------------------------------------------- run folder


class _Interrupt:
    """Ctrl-C sets a flag; the loop saves at the next chunk boundary. A second Ctrl-C aborts."""

    def __init__(self):
        self.requested = False

    def __enter__(self):
        self._old = signal.signal(signal.SIGINT, self._handle)
        return self

    def _handle(self, *_):
        if self.requested:
            signal.signal(signal.SIGINT, self._old)
            raise KeyboardInterrupt
        self.requested = True
        print("\nCtrl-C: finishing the current chunk and saving a checkpoint "
              "(Ctrl-C again to abort without saving)", file=sys.stderr, flush=True)

    def __exit__(self, *exc):
        signal.signal(signal.SIGINT, self._old)
        return False


class NaNLoss(RuntimeError):
    pass


def run_phase(phase: Phase, cfg: TrainConfig, run_dir: Path, logger: Logger,
              interrupt: _Interrupt, max_chunks: int | None = None,
              mesh: Any = None, deadline: float | None = None) -> tuple[Any, dict]:
    """Train one phase to completion (or until interrupted) -> (state, summary).

    With a device mesh, the seed axis of the state is split over its devices. Past `deadline`
    (a time.time() value) the phase saves a checkpoint after the current chunk and stops.
    """
    ckpt_dir = run_dir / "checkpoints" / phase.name
    keys = seed_keys(cfg, phase.name)
    seeds = [cfg.seed + i for i in range(cfg.phase_seeds(phase.name))]
    abstract = jax.eval_shape(phase.init, keys)
    if mesh is not None:
        keys = sharding.shard_batch(keys, mesh)
        abstract = jax.tree_util.tree_map(lambda a: jax.ShapeDtypeStruct(
            a.shape, a.dtype, sharding=sharding.batch_sharding(mesh)), abstract)
    init_s = 0.0  # a resumed phase initialises nothing
    if checkpoints.latest_step(ckpt_dir) is not None:
        it, state = checkpoints.restore(ckpt_dir, abstract)
        logger.truncate(phase.name, it)
        for s in seeds:
            logger.writer(phase.name, s, purge_step=it + 1)
        print(f"[{phase.name}] resumed from {ckpt_dir / str(it)} at iteration {it}")
    else:
        it = 0
        t0 = time.time()
        state = phase.init(keys)
        if mesh is None:  # the placement a resume restores: one program for both
            state = sharding.commit_local(state)
        jax.block_until_ready(state)
        init_s = time.time() - t0
        print(f"[{phase.name}] initialised {len(seeds)} seed(s) in {init_s:.1f} s")
    summary: dict[str, Any] = {"start_iteration": it,
                               "init_s": init_s}
    t_start, chunks, last = time.time(), 0, {}
    bar = tqdm(total=phase.iterations, initial=it, desc=phase.name, unit="it", dynamic_ncols=True,
               disable=None)
    while it < phase.iterations:
        state, metrics = phase.chunk(state)
        metrics = {k: np.asarray(sharding.to_host(v)).mean(axis=1)
                   for k, v in metrics.items()}  # [S]
        it += cfg.chunk
        chunks += 1
        bad = [k for k in phase.loss_keys if not np.all(np.isfinite(metrics[k]))]
        if bad:
            good = checkpoints.latest_step(ckpt_dir)
            bad_seeds = [s for s, v in zip(seeds, metrics[bad[0]], strict=True)
                         if not np.isfinite(v)]
            raise NaNLoss(f"[{phase.name}] non-finite {', '.join(bad)} at iteration {it} "
                          f"(seeds {bad_seeds}); stopped. Last good checkpoint: "
                          f"{ckpt_dir / str(good) if good is not None else 'none'}")
        # seconds since this phase (re)started, compile included: throughput and ETA from the log
        metrics["wall_s"] = np.full(len(seeds), time.time() - t_start)
        logger.log(phase.name, it, seeds, metrics)
        if phase.progress is not None and cfg.eval_every and it % cfg.eval_every == 0:
            logger.log("eval", it, seeds, phase.progress(state))
        last = {k: [float(x) for x in v] for k, v in metrics.items()}
        bar.update(cfg.chunk)
        bar.set_postfix({k: f"{np.mean(v):.3g}" for k, v in list(metrics.items())[:4]})
        if bar.disable:  # output redirected (a log file, a pipe): a line per chunk
            print(progress_line(phase.name, it, phase.iterations, time.time() - t_start,
                                it - summary["start_iteration"], metrics, phase.loss_keys),
                  flush=True)
        late = deadline is not None and time.time() > deadline and it < phase.iterations
        stop = (interrupt.requested or late
                or (max_chunks is not None and chunks >= max_chunks))
        if (it % cfg.checkpoint_every == 0 or it >= phase.iterations or interrupt.requested
                or late):
            checkpoints.save(ckpt_dir, it, state)
        if stop:
            break
    bar.close()
    summary.update(iteration=it, wall_s=time.time() - t_start, final_metrics=last)
    return state, summary


def progress_line(name: str, it: int, total: int, wall_s: float, done: int,
                  metrics: dict[str, np.ndarray], keys: tuple[str, ...]) -> str:
    """One log line of a phase: iterations, ms per iteration (compile included), ETA, and
    the seed-means of the loss metrics and of the collected-grasp success (DDPG), for
    output that is not a terminal."""
    ms = 1e3 * wall_s / max(done, 1)
    eta = (total - it) * ms / 1e3
    vals = " ".join(f"{k} {np.mean(metrics[k]):.4g}" for k in (*keys, "explore_reward")
                    if k in metrics)
    return (f"[{name}] {it}/{total} ({100 * it / total:.0f}%) {ms:.2f} ms/it, "
            f"ETA {int(eta // 60)}m{int(eta % 60):02d}s; {vals}")


def progress_of(cfg: TrainConfig, progress_fn: ProgressFn) -> Callable[[Any], dict]:
    """progress_fn(cfg, env, nets) over the run's own env and networks (cached per
    `program_config`, so a resumed run or another seed's run in the same process reuses the
    compiled evaluation)."""
    return _progress(program_config(cfg), progress_fn)


@functools.lru_cache(maxsize=8)
def _progress(cfg: TrainConfig, progress_fn: ProgressFn) -> Callable[[Any], dict]:
    env, nets, _ = build(cfg)
    return progress_fn(cfg, env, nets)


def train(cfg: TrainConfig, run_dir: Path, max_chunks: int | None = None,
          devices: int | None = None, time_limit_s: float | None = None,
          progress_fn: ProgressFn | None = evaluator.progress_evaluator,
          only: tuple[str, ...] | None = None) -> dict:
    """Run (or continue) every phase of `cfg` in `run_dir`; returns the summary.

    cfg: a validated TrainConfig (`TrainConfig.validate`; the command line and
    `runs.load_config` validate the configs they make).
    devices: how many devices share the seeds (default: the most that divide cfg.seeds).
    time_limit_s: stop (with a checkpoint, resumable) after the first chunk that ends past
    this many seconds from now.
    progress_fn: (cfg, env, nets) -> the DDPG phase's evaluator (state -> per-seed rates
    [S]), logged as phase "eval" every cfg.eval_every iterations; None evaluates nothing.
    only: run just these phases ("ddpg", "sl"); summary.json keeps the other phases' entries.
    """
    deadline = None if time_limit_s is None else time.time() + time_limit_s
    mesh = sharding.mesh_for(devices, cfg.seeds, "seeds")
    run_dir.mkdir(parents=True, exist_ok=True)
    cfg_path = run_dir / "config.json"
    if not cfg_path.exists():
        cfg_path.write_text(json.dumps(cli.to_dict(cfg), indent=2))
    _, _, phases = build(cfg)
    if only is not None:
        phases = [p for p in phases if p.name in only]
    if progress_fn is not None and cfg.eval_every:
        progress = progress_of(cfg, progress_fn)
        phases = [dataclasses.replace(p, progress=progress) if p.name == "ddpg" else p
                  for p in phases]
    logger = Logger(run_dir)
    summary: dict[str, Any] = {"run": str(run_dir), "preset": cfg.preset, "seeds": cfg.seeds,
                               "devices": [str(d) for d in (mesh.devices.ravel() if mesh
                                                            else jax.devices()[:1])],
                               "phases": {}}
    try:
        with _Interrupt() as interrupt:
            for phase in phases:
                n = cfg.phase_seeds(phase.name)  # fewer SL seeds may not split over the mesh
                pmesh = mesh if mesh is not None and n % mesh.devices.size == 0 else None
                _, s = run_phase(phase, cfg, run_dir, logger, interrupt, max_chunks, pmesh,
                                 deadline)
                s["total_wall_s"] = record_segment(run_dir, phase.name, s)
                summary["phases"][phase.name] = s
                if interrupt.requested or s["iteration"] < phase.iterations:
                    summary["stopped"] = True
                    return summary
    finally:
        logger.close()
    path = run_dir / "summary.json"
    if only is not None and path.exists():  # the phases run before
        summary["phases"] = {**json.loads(path.read_text())["phases"], **summary["phases"]}
    path.write_text(json.dumps(summary, indent=2))
    return summary


def main(argv: list[str] | None = None) -> int:
    cmd = cli.Command(
        prog="python -m wce_mjx.train",
        description="Train DDPG (all seeds in one compiled program) and the SL baseline on the "
                    "grasping world. Any config field can be overridden, e.g. "
                    "--ddpg.batch_size 64 --env.camera.image_size 64.")
    cmd.add("--preset", choices=sorted(PRESETS), default="paper",
            help="starting values: 'paper' (the paper's settings, default), 'cpu' (the "
                 "paper's run scaled down to 2 CPU cores: 32x32 images, batch 32, 3,200 "
                 "iterations, about 7 minutes) or 'smoke' (32x32 images, small batches, 128 "
                 "iterations: the pipeline in a few minutes)")
    cmd.add("--resume", metavar="RUN",
            help="continue a stopped run (folder name under experiments/runs/, a path, or "
                 "'latest'); takes its config from the run folder")
    cmd.add("--export", metavar="RUN",
            help="write a run's final parameters alone to <run>/export/ (for evaluating on "
                 "another machine) and exit")
    cmd.add_time_limit("stop after the first chunk that ends past MIN minutes of wall-clock, "
                       "with a checkpoint; continue later with --resume (for job slots of "
                       "fixed length)")
    cmd.add_blocks("object set file to train on (docs/objects.md); the same as "
                   "--env.objects; default: the paper's 18 blocks (assets/blocks.json)")
    cmd.add("--max-chunks", type=int, default=None, help=argparse.SUPPRESS)
    sharding.add_device_args(cmd.parser)
    cmd.add_configs(TrainConfig, skip=("preset",))
    return cmd.run(_main, argv, failures=(NaNLoss,))


def _main(args: argparse.Namespace) -> int:
    sharding.setup(args)
    if args.export:
        print(f"exported to {params.export(resolve_run(args.export))}")
        return 0
    limit_s = cli.time_limit_s(args)
    given = cli.objects(args, cli.overrides(args, TrainConfig, skip=("preset",)))
    if args.resume:
        if given:
            raise ConfigError(f"--resume takes the run's own config; do not also pass "
                              f"{', '.join('--' + k for k in given)}")
        run_dir = resolve_run(args.resume)
        cfg = load_config(run_dir)  # validated
    else:
        cfg = cli.apply(PRESETS[args.preset](), given)
        cfg.validate()
        name = cfg.run_name or f"{cfg.preset}-{datetime.datetime.now():%Y%m%d-%H%M%S}"
        run_dir = RUNS / name
        if (run_dir / "config.json").exists():
            raise ConfigError(f"run_name: {run_dir} already exists; use --resume {name}")
    sharding.resolve_devices(args.devices, cfg.seeds, "seeds")
    print(f"run folder: {run_dir}")
    summary = train(cfg, run_dir, args.max_chunks, args.devices, limit_s)
    if summary.get("stopped"):
        print(f"stopped; continue with: python -m wce_mjx.train --resume {run_dir}")
        return 130
    for name, s in summary["phases"].items():
        fm = {k: f"{np.mean(v):.4g}" for k, v in s["final_metrics"].items()}
        print(f"[{name}] {s['iteration']} iterations in {s['wall_s']:.1f} s; final {fm}")
    print(f"done: {run_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
