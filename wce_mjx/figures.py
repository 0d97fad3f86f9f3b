"""`python -m wce_mjx.figures` (also run by `make eval`, `make figures`): the paper's figures.

- Fig. 1: the critic's Q over the gripper's (x, y) at the best yaw, for one test state,
  beside the state's RGB and depth images (`fig1_q_map.png`).
- Fig. 2: one CE and one WCE iteration on a step-shaped 2-D Q with the optimum at (0.5, 0.5)
  from the initial mean (0.3, 0.3), M = 6, T = 0.2 (`fig2_ce_vs_wce.png`; the toy critic
  `fig2_q`, the searches `fig2_toy`); needs no run.
- Figs. 4, 5: the ablation's success per block (`ablation_bars`, drawn by `wce_mjx.ablate`).
- Training curves from the run's metrics.jsonl (`training_curves.png`).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import sys
from pathlib import Path
from typing import Any

import chex
import jax
import jax.numpy as jnp
import numpy as np

from wce_mjx import blocks, cli, evaluate, report, runs, search
from wce_mjx.config import ConfigError, SearchConfig
from wce_mjx.env import batch_observe, batch_reset


def pyplot() -> Any:
    """matplotlib.pyplot drawing to files (the Agg backend: no display needed); imported on
    first use, so modules that only may draw load no matplotlib."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def q_map(nets: Any, critic: Any, obs: jax.Array, grid: int = 64, yaws: int = 16
          ) -> tuple[np.ndarray, np.ndarray]:
    """Q [grid, grid] over action (x, y) in [-1, 1]^2 maximised over `yaws` yaws, and the
    argmax yaw [grid, grid] (action units). Row 0 is y = +1 (image orientation)."""
    xs = jnp.linspace(-1, 1, grid)
    ys = jnp.linspace(1, -1, grid)
    ws = jnp.linspace(-1, 1, yaws, endpoint=False)
    a = jnp.stack(jnp.meshgrid(xs, ys, ws, indexing="xy"), -1).reshape(-1, 3)  # [g*g*y, 3]

    @jax.jit
    def f(critic, obs, a):
        return nets.q_per_state(critic, obs[None], a[None])[0]

    q = np.asarray(f(critic, obs, a)).reshape(grid, grid, yaws)
    return q.max(-1), np.asarray(ws)[q.argmax(-1)]


FIG2_OPTIMUM = (0.5, 0.5)
FIG2_RADIUS = 0.1  # radius of the disc where Q ~ 1
FIG2_INIT_MEAN = (0.3, 0.3)
FIG2_CONFIG = SearchConfig(iterations=1, population=64, elites=6, init_var=0.09,
                           temperature=0.2, actor_init=True, record_best=False)


def fig2_q(a: jax.Array) -> jax.Array:
    """The Fig. 2 toy critic on [-1, 1]^2: f32[..., 2] -> f32[...], a near-step function.

    Inside the disc of radius FIG2_RADIUS around FIG2_OPTIMUM: 0.99 .. 1.0 (1 at the
    optimum); elsewhere tiny deterministic "noise" in [1e-5, 1e-3] (a hash of a), like an
    imperfect critic's near-zero predictions (paper: 1e-3 or 1e-5).
    """
    a = jnp.asarray(a, jnp.float32)
    r2 = jnp.sum(jnp.square(a - jnp.asarray(FIG2_OPTIMUM, jnp.float32)), axis=-1)
    u = jnp.sin(a[..., 0] * 12.9898 + a[..., 1] * 78.233) * 43758.5453
    u = u - jnp.floor(u)  # pseudo-random in [0, 1)
    low = jnp.power(10.0, -5.0 + 2.0 * u)
    high = 1.0 - 0.01 * r2 / FIG2_RADIUS**2
    return jnp.where(r2 <= FIG2_RADIUS**2, high, low).astype(jnp.float32)


def fig2_toy(key: chex.PRNGKey, config: SearchConfig = FIG2_CONFIG) -> dict[str, np.ndarray]:
    """One CE and one WCE iteration on `fig2_q` from FIG2_INIT_MEAN, same samples (Fig. 2);
    `search.search_trace` checks the key and the config.

    Returns numpy arrays: samples [N, 2], sample_q [N], init_mean [2], elites [M, 2],
    elite_q [M], ce_mean [2], wce_mean [2], ce_weights [M], wce_weights [M], optimum [2],
    radius []. Elites are the same for both (selection does not depend on the weights).
    """
    return {k: np.asarray(v) for k, v in _fig2_jit(key, config=config).items()}


@functools.partial(jax.jit, static_argnames=("config",))
def _fig2_jit(key: chex.PRNGKey, *, config: SearchConfig) -> dict[str, jax.Array]:
    init = jnp.asarray(FIG2_INIT_MEAN, jnp.float32)
    ce = search.search_trace(fig2_q, init, key,
                             dataclasses.replace(config, iterations=1, weighted=False))
    wce = search.search_trace(fig2_q, init, key,
                              dataclasses.replace(config, iterations=1, weighted=True))
    idx = ce["elite_idx"][0]
    out = dict(samples=ce["candidates"][0, 1:], sample_q=ce["q"][0, 1:], init_mean=init,
               elites=ce["candidates"][0, idx], elite_q=ce["q"][0, idx],
               ce_mean=ce["mean"][0], wce_mean=wce["mean"][0], ce_weights=ce["weights"][0],
               wce_weights=wce["weights"][0], optimum=jnp.asarray(FIG2_OPTIMUM, jnp.float32),
               radius=jnp.float32(FIG2_RADIUS))
    return out


def default_block(objects: blocks.ObjectSet) -> int:
    """The Fig. 1 object of a set: its first test object (the catalog's block_1), else its
    first object."""
    return (objects.test_ids or objects.ids)[0]


def fig1(env: Any, nets: Any, critic: Any, path: Path, block_id: int | None = None,
         seed: int = 0) -> dict[str, Any]:
    """Fig. 1 for one placement of `block_id` (None: `default_block` of the env's set)."""
    plt = pyplot()
    block_id = default_block(env.objects) if block_id is None else block_id
    env.objects.index(block_id)  # ValueError for an id outside the env's set
    states = batch_reset(env, jax.random.PRNGKey(seed)[None], jnp.asarray([block_id], jnp.int32))
    obs = batch_observe(env, states)[0]  # one program each, not one per eager op
    state = jax.tree_util.tree_map(lambda x: x[0], states)
    qmax, _ = q_map(nets, critic, obs)
    half = env.config.workspace_half
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.6))
    axes[0].imshow(np.asarray(obs[..., :3]))
    axes[0].set_title(f"RGB: block_{block_id} ({env.objects.block(block_id).name})")
    axes[1].imshow(np.asarray(obs[..., 3]), cmap="gray")
    axes[1].set_title("depth (height above table)")
    im = axes[2].imshow(qmax, extent=(-half, half, -half, half), cmap="viridis", vmin=0, vmax=1)
    bx, by = float(state.pose[0]), float(state.pose[1])
    axes[2].plot([bx], [by], "r+", ms=10, label="block COM")
    axes[2].set_title("critic Q(s, (x, y, best yaw))")
    axes[2].set_xlabel("x (m)")
    axes[2].set_ylabel("y (m)")
    axes[2].legend(fontsize=7, loc="lower right")
    fig.colorbar(im, ax=axes[2], fraction=0.046)
    for ax in axes[:2]:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return {"block": block_id, "q_max": float(qmax.max()), "q_min": float(qmax.min())}


def fig2(path: Path, seed: int = 0) -> dict[str, Any]:
    """Fig. 2: CE vs WCE means after one iteration on the toy step Q."""
    plt = pyplot()
    d = fig2_toy(jax.random.PRNGKey(seed))
    g = np.linspace(-1, 1, 200)
    qq = np.asarray(fig2_q(jnp.stack(np.meshgrid(g, g), -1)))
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.contourf(g, g, qq, levels=[0, 0.5, 1.01], colors=["#f4f4f4", "#cde6cd"])
    ax.scatter(*d["samples"].T, marker="*", s=25, c="0.45", label="samples")
    ax.scatter(*d["elites"].T, s=110, facecolors="none", edgecolors="tab:blue",
               label=f"elites (M={len(d['elites'])})")
    ax.scatter(*d["optimum"], marker="*", s=260, c="gold", edgecolors="k", label="optimum")
    ax.scatter(*d["init_mean"], marker="^", s=90, c="tab:green", label="initial mean")
    ax.scatter(*d["ce_mean"], marker="s", s=80, c="tab:red", label="CE mean")
    ax.scatter(*d["wce_mean"], marker="D", s=80, c="tab:purple", label="WCE mean (T=0.2)")
    ax.set_xlim(-0.4, 1.0)
    ax.set_ylim(-0.4, 1.0)
    ax.set_aspect("equal")
    ax.set_title("Fig. 2: CE vs WCE, one iteration")
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    opt = d["optimum"]
    return {"ce_dist": float(np.linalg.norm(d["ce_mean"] - opt)),
            "wce_dist": float(np.linalg.norm(d["wce_mean"] - opt))}


def ablation_bars(rates: dict[str, dict[int, float]], split: str, path: Path, title: str,
                  objects: blocks.ObjectSet) -> None:
    """Figs. 4, 5: success rate per object of `split` in `objects` (bars), one bar per
    variant of `rates` ({variant: {block id: rate}}, `stats.per_block_rates`) -> PNG."""
    plt = pyplot()
    ids = objects.split_ids(split)
    variants = list(rates)
    width = 0.8 / len(variants)
    fig, ax = plt.subplots(figsize=(max(6, 1.1 * len(ids) + 2), 3.6))
    x = np.arange(len(ids))
    for i, v in enumerate(variants):
        ax.bar(x + (i - (len(variants) - 1) / 2) * width, [100 * rates[v][b] for b in ids],
               width, label=report.ABLATION_LABELS.get(v, v))
    ax.set_xticks(x, [f"block_{b}\n{objects.block(b).name}" for b in ids], fontsize=8)
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(0, 105)
    ax.set_title(title)
    ax.legend(fontsize=7, ncol=len(variants), loc="upper center", bbox_to_anchor=(0.5, -0.25))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def training_curves(run_dirs: Path | tuple[Path, ...], path: Path) -> list[str]:
    """Per-seed curves of every metric logged by a run (or by several runs of one experiment,
    each seed from its own run) -> PNG; returns the metrics drawn."""
    plt = pyplot()
    dirs = (run_dirs,) if isinstance(run_dirs, Path) else tuple(run_dirs)
    recs = [json.loads(x) for d in dirs if (d / "metrics.jsonl").exists()
            for x in (d / "metrics.jsonl").read_text().splitlines() if x]
    panels = [("ddpg", "critic_loss"), ("ddpg", "actor_loss"), ("ddpg", "q_mean"),
              ("ddpg", "explore_reward"), ("ddpg", "eps"), ("ddpg", "sigma"), ("ddpg", "beta"),
              ("eval", "actor_success"), ("eval", "wce_success"), ("sl", "sl_loss")]
    panels = [p for p in panels if any(r["phase"] == p[0] and p[1] in r for r in recs)]
    cols = 4
    rows = (len(panels) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 2.8 * rows), squeeze=False)
    for ax, (phase, key) in zip(axes.ravel(), panels, strict=False):
        for s in sorted({r["seed"] for r in recs if r["phase"] == phase}):
            pts = [(r["iteration"], r[key]) for r in recs
                   if r["phase"] == phase and r["seed"] == s and key in r]
            if pts:
                ax.plot(*zip(*pts, strict=True), lw=1, label=f"seed {s}")
        ax.set_title(f"{phase}: {key}", fontsize=9)
        ax.set_xlabel("iteration", fontsize=8)
    for ax in axes.ravel()[len(panels):]:
        ax.axis("off")
    axes.ravel()[0].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [f"{p}/{k}" for p, k in panels]


def main(argv: list[str] | None = None) -> int:
    cmd = cli.Command(prog="python -m wce_mjx.figures",
                      description="Draw Figs. 1, 2 and the training curves of a run (or of "
                                  "several runs of one experiment) into "
                                  "experiments/results/<run>/.")
    cmd.add_run(help="'none' draws only Fig. 2")
    cmd.add_out("results folder (default experiments/results/<run name>)")
    cmd.add("--block", type=int, default=None,
            help="object id of the Fig. 1 state, one of the run's object set (default: the "
                 "set's first test object)")
    return cmd.run(_main, argv)


def _main(args: Any) -> int:
    if args.run == "none":
        out = Path(args.out or runs.RESULTS / "figures")
        out.mkdir(parents=True, exist_ok=True)
        print(fig2(out / "fig2_ce_vs_wce.png"))
        return 0
    env, nets, params, run_dirs = evaluate.load(args.run)
    block = default_block(env.objects) if args.block is None else args.block
    if block not in env.block_ids:
        raise ConfigError(f"--block: {block} is not an object of the run's set "
                          f"{env.objects.path.name} (ids {', '.join(map(str, env.block_ids))})")
    out = Path(args.out) if args.out else runs.RESULTS / runs.runs_name(run_dirs)
    out.mkdir(parents=True, exist_ok=True)
    critic0 = jax.tree_util.tree_map(lambda x: x[0], params["critic"])
    info = {"fig1": fig1(env, nets, critic0, out / "fig1_q_map.png", block),
            "fig2": fig2(out / "fig2_ce_vs_wce.png"),
            "curves": training_curves(run_dirs, out / "training_curves.png")}
    (out / "figures.json").write_text(json.dumps(info, indent=2))
    print(f"wrote {out}/fig1_q_map.png, fig2_ce_vs_wce.png, training_curves.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
