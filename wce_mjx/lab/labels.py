"""`python -m wce_mjx.lab.labels`: do SL's targets grasp? (issue 28: SL below the paper)

SL (`wce_mjx.sl`) regresses the actor's network onto each block's predefined grasps
(assets/blocks.json, plus their images under the block's planar symmetries) moved with the
block's pose. If a label fails in this simulator, SL cannot exceed the share of labels that
succeed, however well it fits. This grasps every label of every block at Table I's
placements (`evaluator.make_episodes` with EvalConfig(episodes=--episodes), the same placement
seed as `wce_mjx.evaluate`) and reports per block: the labels, each label's success, the
mean over labels (what SL reaches if it picks a label at random), the best label's and the
share of placements where some label succeeds. Labels outside the workspace are skipped
where the block has another inside it, as SL's loss does (`sl.nearest_grasp_loss`).

Writes labels.json and labels.md into --out.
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

from wce_mjx import cli, evaluator, runs, sl, stats
from wce_mjx.config import CameraConfig, ConfigError, EnvConfig, EvalConfig
from wce_mjx.env import GraspEnv, batch_grasp


def label_outcomes(env: GraspEnv, episodes: evaluator.Episodes) -> tuple[np.ndarray, np.ndarray]:
    """(success [E, G], used [E, G]) of grasping each episode's block with each of its
    labels (G = the most labels of any object; `used` marks the labels SL's loss uses)."""
    table, valid = sl.grasp_table(env.objects)
    rows = np.asarray(jax.vmap(env.row)(jnp.asarray(episodes.block_ids)))
    targets = jax.vmap(sl.world_targets, (0, 0, None))(
        episodes.states.pose, jnp.asarray(table[rows]), env.config.workspace_half)  # [E, G, 3]
    valid = valid[rows]
    inside = np.all(np.abs(np.asarray(targets)[..., :2]) <= 1.0, axis=-1) & valid
    used = np.where(inside.any(axis=1, keepdims=True), inside, valid)
    e, g = valid.shape
    states = jax.tree_util.tree_map(lambda x: jnp.repeat(x, g, axis=0), episodes.states)
    flat = targets.reshape(e * g, 3)
    batch = evaluator.grasp_batch(e * g)
    reward, _ = evaluator.chunked(functools.partial(batch_grasp, env), e * g, batch, states, flat)
    return np.asarray(reward).reshape(e, g), used


def summarise(env: GraspEnv, block_ids: np.ndarray, success: np.ndarray,
              used: np.ndarray) -> list[dict[str, Any]]:
    """Per object: its labels' success (over the placements that use them) and the
    summaries of the module docstring."""
    table, _ = sl.grasp_table(env.objects)
    out = []
    for b in env.objects.blocks:
        m = block_ids == b.id
        if not m.any():
            continue
        s, u = success[m], used[m]
        per = [float(s[u[:, j], j].mean()) if u[:, j].any() else None
               for j in range(s.shape[1])]
        rates = [r for r in per if r is not None]
        row = env.objects.index(b.id)
        out.append({
            "block": b.id, "name": b.name, "split": b.split, "placements": int(m.sum()),
            "labels": [[round(float(v), 4) for v in table[row, j]]
                       for j in range(s.shape[1]) if per[j] is not None],
            "label_success": rates,
            "mean_label_success": float(np.sum(s * u) / np.sum(u)),
            "best_label_success": max(rates),
            "any_label_success": float(np.mean(np.any((s > 0) & u, axis=1)))})
    return out


def markdown(report: dict[str, Any]) -> str:
    m = report["meta"]
    lines = ["# Do SL's labels grasp?", "",
             f"Every predefined grasp (with its symmetric images) of each block at Table I's "
             f"placements ({m['episodes']} per block, placement seed {m['placement_seed']}); "
             f"{m['card']}. Mean: over labels and placements (SL picking a label at random); "
             "any: some label succeeds at the placement.", "",
             "| block | split | labels | each label's success | mean | best | any |",
             "|---|---|---|---|---|---|---|"]
    pct = lambda v: f"{100 * v:.0f}%"  # noqa: E731
    for r in report["blocks"]:
        lines.append(f"| {r['name']} | {r['split']} | {len(r['label_success'])} | "
                     f"{', '.join(pct(v) for v in r['label_success'])} | "
                     f"{pct(r['mean_label_success'])} | {pct(r['best_label_success'])} | "
                     f"{pct(r['any_label_success'])} |")
    for split, v in report["splits"].items():
        lines.append(f"| **all {split}** | | | | {pct(v['mean_label_success'])} | | "
                     f"{pct(v['any_label_success'])} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    cmd = cli.Command(
        prog="python -m wce_mjx.lab.labels",
        description="Grasp every predefined SL label of every block at Table I's placements: "
                    "how often SL's targets succeed (labels.{json,md}).")
    cmd.add("--episodes", type=int, default=20,
            help="placements per block (default 20, the CPU check's)")
    cmd.add_blocks()
    cmd.add("--out", required=True, help="output folder")
    return cmd.run(_main, argv)


def _main(args: Any) -> int:
    if args.episodes < 1:
        raise ConfigError(f"--episodes: must be >= 1, got {args.episodes}")
    # the camera changes no outcome (placements and grasps do not see it): render small
    env = GraspEnv(EnvConfig(objects=args.blocks or "", camera=CameraConfig(image_size=32)))
    t0 = time.time()
    cfg = EvalConfig(episodes=args.episodes)
    episodes = evaluator.make_episodes(env, cfg)
    success, used = label_outcomes(env, episodes)
    blocks_out = summarise(env, episodes.block_ids, success, used)
    splits = {}
    for split in env.objects.splits:
        m = stats.split_mask(episodes.block_ids, split, env.objects)
        if m.any():
            splits[split] = {
                "mean_label_success": float(np.sum(success[m] * used[m]) / np.sum(used[m])),
                "any_label_success": float(np.mean(np.any((success[m] > 0) & used[m],
                                                          axis=1)))}
    report = {"meta": {"episodes": args.episodes, "placement_seed": cfg.placement_seed,
                       "env": cli.to_dict(env.config), **runs.provenance(),
                       "wall_s": time.time() - t0},
              "blocks": blocks_out, "splits": splits}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "labels.json").write_text(json.dumps(report, indent=1))
    (out / "labels.md").write_text(markdown(report))
    print(markdown(report))
    print(f"wrote {out}/labels.json, labels.md ({time.time() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
