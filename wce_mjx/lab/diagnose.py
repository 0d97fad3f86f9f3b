"""`python -m wce_mjx.lab.diagnose --run RUN`: why a trained DDPG agent does (not) grasp.

Table I says *whether* the actor and the searches succeed; this says what the networks do,
on placements of the training blocks (the same placement seed as `wce_mjx.evaluate`, so no
new information about the test blocks is used to choose anything):
- actor: the share of greedy actions at the edge of tanh (|a| > 0.99 in any coordinate; a
  saturated actor sits in a corner of the action box) and the mean action;
- critic: Q at the actor's action and over `samples` uniform actions per state (mean, max),
  and whether its ranking knows where the block is: the median distance (m) from the block's
  COM of the best of the uniform actions, against that of a uniform action (a critic that
  learned nothing gives the same distance);
- chance: with `--random-grasps N`, the success of N uniform random grasps per block, i.e.
  the positive rate the replay starts from;
- ranking: with `--critic-auc N`, each seed's critic scored on N uniform random grasps at new
  placements of the training blocks (ROC AUC, log loss against the base rate's), the measure
  `wce_mjx.lab.probe` uses, so that DDPG's critic and the probe's can be compared.
Writes diagnose.json and diagnose.md into --out (default experiments/results/<run>/).
"""

from __future__ import annotations

import functools
import json
import sys
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from wce_mjx import cli, evaluate, evaluator, runs
from wce_mjx.blocks import ObjectSet
from wce_mjx.config import ConfigError, EvalConfig
from wce_mjx.ddpg import saturated_share
from wce_mjx.env import batch_grasp, batch_reset
from wce_mjx.report import meta_for, unfinished_note


@functools.partial(jax.jit, static_argnums=(0, 5, 7))
def networks_report(nets: Any, actor: Any, critic: Any, obs: jax.Array, com_xy: jax.Array,
                    workspace_half: float, key: jax.Array, samples: int) -> dict[str, jax.Array]:
    """One seed's actor and critic on states obs [E, S, S, 4] whose block COMs are com_xy
    [E, 2] (m): scalars, and the mean action [3] (one program per networks and shapes)."""
    a = nets.actor(actor, obs)  # [E, 3]
    e = obs.shape[0]
    uniform = jax.random.uniform(key, (e, samples, 3), minval=-1.0, maxval=1.0)
    if nets.ensemble == 1:  # ranked by the logit (a saturated sigmoid ties)
        h = nets.features(critic, obs)
        q_actor = nets.output(nets.q_logit_from_features(critic, h, a))
        logit = jax.vmap(lambda hh, aa: nets.q_logit_from_features(
            critic, jnp.broadcast_to(hh, (samples, *hh.shape)), aa))(h, uniform)  # [E, samples]
        q = nets.output(logit)
    else:  # an ensemble: its members' mean Q
        q_actor = nets.critic(critic, obs, a)
        q = logit = nets.q_per_state(critic, obs, uniform)
    best = uniform[jnp.arange(e), jnp.argmax(logit, axis=1)]
    dist = lambda act: jnp.linalg.norm(act[:, :2] * workspace_half - com_xy, axis=-1)  # noqa: E731
    return {
        "actor_saturated": saturated_share(a),
        "actor_mean_action": jnp.mean(a, axis=0),
        "actor_dist_to_com_m": jnp.median(dist(a)),
        "q_at_actor_mean": jnp.mean(q_actor),
        "q_uniform_mean": jnp.mean(q),
        "q_uniform_max": jnp.max(q),
        "best_uniform_dist_to_com_m": jnp.median(dist(best)),
        "uniform_dist_to_com_m": jnp.median(dist(uniform[:, 0])),
    }


def random_grasp_success(env: Any, n: int, key: jax.Array) -> dict[int, float]:
    """Success rate of n uniform random grasps (x, y, yaw) per object of the env's set,
    placements uniform."""
    out = {}
    for b in env.objects.blocks:
        key, k_place, k_act = jax.random.split(key, 3)
        states = batch_reset(env, jax.random.split(k_place, n), jnp.full(n, b.id, jnp.int32))
        actions = jax.random.uniform(k_act, (n, 3), minval=-1.0, maxval=1.0)
        out[b.id] = float(jnp.mean(batch_grasp(env, states, actions)[0]))
    return out


def critic_ranking(env: Any, nets: Any, critics: Any, n: int, key: jax.Array,
                   batch: int = 2048) -> list[dict[str, float]]:
    """Each seed's critic (params with a leading seed axis) on n uniform random grasps of the
    training blocks at placements drawn from `key`: probe.critic_scores (ROC AUC, ...), plus the
    grasps' successes. The base rate is those grasps' own success rate."""
    from wce_mjx.lab import probe
    from wce_mjx.task import GraspTask

    data = evaluator.uniform_grasps(GraspTask(env), key, n, min(batch, n))
    q_of = jax.jit(lambda p, obs, a: probe.critic_q(nets, p, obs, a))
    base = float(data["reward"].mean())
    out = []
    for s in range(jax.tree_util.tree_leaves(critics)[0].shape[0]):
        q = probe.predict(q_of, evaluator.seed_params(critics, s), data)
        out.append({**probe.critic_scores(q, data["reward"], base),
                    "successes": int(data["reward"].sum())})
    return out


def markdown(report: dict[str, Any], objects: ObjectSet) -> str:
    """diagnose.md of a report on a run whose world holds `objects`."""
    m = report["meta"]
    lines = [f"# Diagnosis of {m['run']}", "",
             f"{m['states']} placements of the training blocks, {m['samples']} uniform actions "
             f"per state; diagnosed on {m.get('card', '?')} at commit {m.get('commit', '?')} "
             f"(where the run trained: its provenance).", "",
             *unfinished_note(m),
             "| seed | actor saturated | actor mean action | Q(actor) | Q uniform mean / max | "
             "COM dist: actor / best uniform / uniform (m) |", "|---|---|---|---|---|---|"]
    for s, r in enumerate(report["seeds"]):
        act = ", ".join(f"{x:+.2f}" for x in r["actor_mean_action"])
        lines.append(f"| {s} | {100 * r['actor_saturated']:.0f}% | ({act}) | "
                     f"{r['q_at_actor_mean']:.3g} | {r['q_uniform_mean']:.3g} / "
                     f"{r['q_uniform_max']:.3g} | {r['actor_dist_to_com_m']:.3f} / "
                     f"{r['best_uniform_dist_to_com_m']:.3f} / "
                     f"{r['uniform_dist_to_com_m']:.3f} |")
    if report.get("critic_ranking"):
        cr = report["critic_ranking"]
        lines += ["", f"Critic ranking of {m['critic_auc_grasps']} uniform random grasps at new "
                  f"placements of the training blocks ({cr[0]['successes']} successes):", "",
                  "| seed | ROC AUC | log loss (base rate) | mean Q |", "|---|---|---|---|"]
        for s, r in enumerate(cr):
            lines.append(f"| {s} | {r['auc']:.3f} | {r['log_loss']:.4f} "
                         f"({r['base_rate_log_loss']:.4f}) | {r['q_mean']:.4f} |")
    if report.get("random_grasps"):
        rg = report["random_grasps"]
        lines += ["", f"Uniform random grasps, {m['random_grasps']} per block:", "",
                  "| block | split | success |", "|---|---|---|"]
        for b in objects.blocks:
            lines.append(f"| {b.name} | {b.split} | {100 * rg[str(b.id)]:.2f}% |")
        for split in objects.splits:
            ids = objects.split_ids(split)
            lines.append(f"| **mean** | {split} | "
                         f"{100 * np.mean([rg[str(i)] for i in ids]):.2f}% |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    cmd = cli.Command(
        prog="python -m wce_mjx.lab.diagnose",
        description="What a trained run's actor and critic do on placements of the training "
                    "blocks (saturation, Q levels, whether the critic's ranking finds the "
                    "block), and optionally the success of uniform random grasps per block. "
                    "Writes diagnose.{json,md}.")
    cmd.add_run()
    cmd.add_out()
    cmd.add("--episodes", type=int, default=12,
            help="placements per training block (default 12)")
    cmd.add("--samples", type=int, default=256,
            help="uniform actions per state for the critic (default 256)")
    cmd.add("--random-grasps", type=int, default=0, metavar="N",
            help="also grasp N uniform random actions per block (0 = skip)")
    cmd.add("--critic-auc", type=int, default=0, metavar="N",
            help="also score each critic on N uniform random grasps of the training blocks "
                 "(ROC AUC, log loss; 0 = skip)")
    cmd.add("--collect-batch", type=int, default=2048,
            help="worlds per grasp call of --critic-auc (default 2048; on a CPU use <= 250)")
    cmd.add("--seed", type=int, default=0, help="key of the uniform samples")
    return cmd.run(_main, argv)


def _main(args: Any) -> int:
    for name in ("episodes", "samples", "collect_batch"):
        if getattr(args, name) < 1:
            raise ConfigError(f"--{name.replace('_', '-')}: must be >= 1, "
                              f"got {getattr(args, name)}")
    for name in ("random_grasps", "critic_auc"):
        if getattr(args, name) < 0:
            raise ConfigError(f"--{name.replace('_', '-')}: must be >= 0, "
                              f"got {getattr(args, name)}")
    env, nets, params, run_dirs = evaluate.load(args.run)
    t0 = time.time()
    ecfg = EvalConfig(episodes=args.episodes)
    episodes = evaluator.make_episodes(env, ecfg, env.objects.train_ids)
    com = episodes.states.pose[:, :2]
    key = jax.random.PRNGKey(args.seed)
    seeds = []
    for s in range(jax.tree_util.tree_leaves(params["actor"])[0].shape[0]):
        seeds.append(jax.device_get(networks_report(
            nets, evaluator.seed_params(params["actor"], s),
            evaluator.seed_params(params["critic"], s), episodes.obs, com,
            env.config.workspace_half, key, args.samples)))
    seeds = [{k: (float(v) if np.ndim(v) == 0 else [float(x) for x in v]) for k, v in r.items()}
             for r in seeds]
    report: dict[str, Any] = {
        "meta": {**meta_for(run_dirs, ecfg, params, 0.0),
                 "states": int(len(episodes.block_ids)), "samples": args.samples,
                 "random_grasps": args.random_grasps},
        "seeds": seeds}
    if args.random_grasps:
        rg = random_grasp_success(env, args.random_grasps, jax.random.fold_in(key, 1))
        report["random_grasps"] = {str(k): v for k, v in rg.items()}
    if args.critic_auc:
        report["critic_ranking"] = critic_ranking(env, nets, params["critic"], args.critic_auc,
                                                  jax.random.fold_in(key, 2), args.collect_batch)
        report["meta"]["critic_auc_grasps"] = args.critic_auc
    report["meta"]["wall_s"] = time.time() - t0
    out = Path(args.out) if args.out else runs.RESULTS / runs.runs_name(run_dirs)
    out.mkdir(parents=True, exist_ok=True)
    (out / "diagnose.json").write_text(json.dumps(report, indent=2))
    text = markdown(report, env.objects)
    (out / "diagnose.md").write_text(text)
    print(text)
    print(f"wrote {out}/diagnose.json, diagnose.md ({report['meta']['wall_s']:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
