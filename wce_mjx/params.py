"""Trained parameters of a run, rebuilt from its config and networks alone (no trainer).

A run's parameters are {"actor", "critic"} (phase "ddpg") and "sl" (phase "sl": the actor's
architecture regressed onto predefined grasps), each a pytree whose leaves carry a leading
seed axis [S, ...] (S = `TrainConfig.phase_seeds(phase)`). Their shapes come from
`jax.eval_shape` of the networks' init (`abstract`), the way Brax's `load_policy` rebuilds a
policy from its network config: nothing is compiled, no world and no trainer is built.

`load` reads each phase's parameters from the newest training checkpoint, restoring only
their subtree of the saved state (the replay, worlds and optimiser state are not read), or,
where a phase has no checkpoint, from `<run>/export/<phase>/` (`export`: the parameters alone,
small enough to move between machines).

`load_runs` reads several runs of one experiment (the same config but for the fields that name
their seeds, `SEED_FIELDS`) as one: their seeds concatenated in order, so that seeds trained in
separate commands, or on separate machines, are evaluated together.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp

from wce_mjx import checkpoints, cli, runs, task
from wce_mjx.config import ConfigError, TrainConfig
from wce_mjx.networks import Networks, abstract_params, make_networks

PHASES = ("ddpg", "sl")


def networks(cfg: TrainConfig) -> Networks:
    """The actor and critic of a run: `cfg.net` on the grasp world's observations
    (`task.obs_shape(cfg.env)`) and actions (`task.ACTION_DIM`)."""
    return make_networks(cfg.net, task.obs_shape(cfg.env), task.ACTION_DIM, task.CRITIC_OUTPUT,
                         cfg.env)


def phases(cfg: TrainConfig) -> tuple[str, ...]:
    """The phases a run trains: "ddpg", then "sl" with `cfg.train_sl`."""
    return PHASES if cfg.train_sl else PHASES[:1]


def iterations(cfg: TrainConfig, phase: str) -> int:
    """How many iterations `phase` trains for."""
    return {"ddpg": cfg.ddpg.iterations, "sl": cfg.sl.iterations}[phase]


def abstract(cfg: TrainConfig, phase: str, nets: Networks | None = None) -> dict[str, Any]:
    """The parameters of `phase` as jax.ShapeDtypeStruct pytrees with the leading seed axis:
    {"actor": ..., "critic": ...} for "ddpg", {"sl": ...} for "sl"."""
    actor, critic = abstract_params(nets or networks(cfg))
    n = cfg.phase_seeds(phase)

    def seeds(tree: Any) -> Any:
        return jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct((n, *x.shape), x.dtype),
                                      tree)

    return {"actor": seeds(actor), "critic": seeds(critic)} if phase == "ddpg" else {
        "sl": seeds(actor)}


# Where a phase's parameters lie in its checkpointed training state, by the state's field
# names (ddpg.TrainState.agent.actor / .critic, sl.SLState.params), and back.
def _in_state(phase: str, params: dict[str, Any]) -> dict[str, Any]:
    return {"agent": params} if phase == "ddpg" else {"params": params["sl"]}


def _from_state(phase: str, state: dict[str, Any]) -> dict[str, Any]:
    return dict(state["agent"]) if phase == "ddpg" else {"sl": state["params"]}


def from_checkpoint(ckpt_dir: Path, cfg: TrainConfig, phase: str,
                    nets: Networks | None = None) -> tuple[int, dict[str, Any]]:
    """(step, parameters) of the newest training checkpoint of `phase` in `ckpt_dir`, read
    without the rest of the training state; CheckpointError when missing or mismatched."""
    want = _in_state(phase, abstract(cfg, phase, nets))
    step, state = checkpoints.restore(ckpt_dir, want, partial=True)
    return step, _from_state(phase, state)


def load(run_dir: Path) -> dict[str, Any]:
    """Trained parameters of a run (leading seed axis): {'actor', 'critic', 'sl'} plus
    'config' (its TrainConfig), 'nets' (its Networks) and 'trained' ({phase: [iteration
    reached, iterations]}). A phase other than DDPG that never started is left out, with a
    warning; a DDPG phase without checkpoint or export raises CheckpointError."""
    cfg = runs.load_config(run_dir)
    nets = networks(cfg)
    out: dict[str, Any] = {"config": cfg, "nets": nets, "trained": {}}
    for phase in phases(cfg):
        ckpt, exported = run_dir / "checkpoints" / phase, run_dir / runs.EXPORT / phase
        if checkpoints.latest_step(ckpt) is None and exported.exists():
            step, params = checkpoints.restore(exported, abstract(cfg, phase, nets))
        elif checkpoints.latest_step(ckpt) is None and phase != "ddpg":
            print(f"warning: {phase} has not started in {run_dir} (no checkpoint); its "
                  f"parameters are left out", file=sys.stderr)
            continue
        else:
            step, params = from_checkpoint(ckpt, cfg, phase, nets)
        total = iterations(cfg, phase)
        if step < total:
            print(f"warning: {phase} parameters are at iteration {step} of {total} (run not "
                  f"finished)", file=sys.stderr)
        out.update(params)
        out["trained"][phase] = [int(step), int(total)]
    return out


def export(run_dir: Path) -> Path:
    """Write the newest parameters of every phase to `<run>/export/<phase>/` (Orbax, no
    replay buffer or optimiser state: ~15 MB per 5 seeds and network) and return the folder."""
    cfg = runs.load_config(run_dir)
    nets = networks(cfg)
    for phase in phases(cfg):
        ckpt, exported = run_dir / "checkpoints" / phase, run_dir / runs.EXPORT / phase
        step = checkpoints.latest_step(ckpt)
        if step is None and checkpoints.latest_step(exported) is not None:
            continue  # a run rebuilt from its export (a kept seed): nothing newer to export
        if phase != "ddpg" and step is None:
            print(f"warning: {phase} has not started (no checkpoint); not exported",
                  file=sys.stderr)
            continue
        if step is not None and checkpoints.latest_step(exported) == step:
            print(f"{phase}: iteration {step} is exported already")
            continue
        step, params = from_checkpoint(ckpt, cfg, phase, nets)
        checkpoints.save(exported, step, params, keep=1)
    return run_dir / runs.EXPORT


# Fields that say which seeds a run trained, and how it was scheduled, not what it trained:
# runs whose configs differ only in these are seeds of one experiment.
SEED_FIELDS = ("seed", "seeds", "sl_seeds", "train_sl", "run_name", "seed_vmap")


def seed_ids(cfg: TrainConfig, phase: str) -> list[int]:
    """The seeds `phase` of a run with config `cfg` trains (`TrainConfig.seed` upwards);
    [] for SL without `cfg.train_sl`."""
    if phase == "sl" and not cfg.train_sl:
        return []
    return [cfg.seed + i for i in range(cfg.phase_seeds(phase))]


def experiment_diff(a: TrainConfig, b: TrainConfig) -> list[str]:
    """Dotted config fields, beyond SEED_FIELDS, where two runs differ ([] = one experiment)."""
    def flat(cfg: TrainConfig) -> dict[str, Any]:
        out: dict[str, Any] = {}

        def walk(d: dict[str, Any], prefix: str) -> None:
            for k, v in d.items():
                if isinstance(v, dict):
                    walk(v, f"{prefix}{k}.")
                else:
                    out[prefix + k] = v
        walk(cli.to_dict(dataclasses.replace(cfg, **{f: getattr(TrainConfig(), f)
                                                     for f in SEED_FIELDS})), "")
        return out
    fa, fb = flat(a), flat(b)
    return [f"{k} ({fa.get(k)!r} vs {fb.get(k)!r})" for k in sorted(set(fa) | set(fb))
            if fa.get(k) != fb.get(k)]


def load_runs(run_dirs: Sequence[Path]) -> dict[str, Any]:
    """Trained parameters of one or more runs of one experiment, as `load` gives one run's:
    each phase's seeds concatenated in the order of `run_dirs` (SL from the runs that trained
    it), plus 'seeds' and 'sl_seeds' (the seed numbers, in that order), 'runs' (the folders)
    and 'trained' ({phase: [the least iteration reached over the runs, iterations]}).
    ConfigError when the runs are not seeds of one experiment (`experiment_diff`) or share a
    seed; CheckpointError as `load`."""
    run_dirs = [Path(d) for d in run_dirs]
    if not run_dirs:
        raise ConfigError("no run folder given")
    cfgs = [runs.load_config(d) for d in run_dirs]
    for d, cfg in zip(run_dirs[1:], cfgs[1:], strict=True):
        diff = experiment_diff(cfgs[0], cfg)
        if diff:
            raise ConfigError(f"{d} is not a seed of the experiment of {run_dirs[0]}: "
                              f"{'; '.join(diff[:4])}")
    for phase in PHASES:
        ids = [s for cfg in cfgs for s in seed_ids(cfg, phase)]
        twice = sorted({s for s in ids if ids.count(s) > 1})
        if twice:
            raise ConfigError(f"{phase} seed(s) {twice} trained by more than one of the runs "
                              f"{', '.join(d.name for d in run_dirs)}")
    loaded = [load(d) for d in run_dirs]
    if len(loaded) == 1:
        one = loaded[0]
        return {**one, "seeds": seed_ids(cfgs[0], "ddpg"),
                "sl_seeds": seed_ids(cfgs[0], "sl") if "sl" in one else [], "runs": run_dirs}
    out: dict[str, Any] = {"config": cfgs[0], "nets": loaded[0]["nets"], "trained": {},
                           "runs": run_dirs}
    for keys, phase in ((("actor", "critic"), "ddpg"), (("sl",), "sl")):
        have = [(c, p) for c, p in zip(cfgs, loaded, strict=True) if keys[0] in p]
        if not have:
            continue
        for k in keys:
            out[k] = jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs),
                                            *[p[k] for _, p in have])
        reached = [p["trained"][phase] for _, p in have]
        out["trained"][phase] = [min(r[0] for r in reached), reached[0][1]]
        out["seeds" if phase == "ddpg" else "sl_seeds"] = [s for c, _ in have
                                                           for s in seed_ids(c, phase)]
    out.setdefault("sl_seeds", [])
    return out
