"""`python -m wce_mjx.ablate`: the paper's ablation of WCE's three enhancements (Figs. 4, 5).

Variants (all with the same R, N, M, sigma^2, T; paper: R = 3): WCE (= DDPG-WCE), CE, WCE
without actor_init (search starts at 0), without weighted_statistic (equal elite weights),
without record_best (return the last elite mean). Success per block on the training blocks
(Fig. 4) and the testing blocks (Fig. 5), on the same placements and search noise as
`wce_mjx.evaluate`. Writes `experiments/results/<run>/ablation.{json,md}`,
`ablation_per_block.csv`, `ablation_outcomes.npz`, `fig4_ablation_train.png`,
`fig5_ablation_test.png`.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from wce_mjx import blocks, cli, evaluate, runs

VARIANTS = ("DDPG-WCE", "CE", "w/o actor_init", "w/o weighted_statistic", "w/o record_best")
LABELS = {"DDPG-WCE": "WCE", "CE": "CE"}
FIGURES = (("train", "fig4_ablation_train.png", "Fig. 4: success on training blocks"),
           ("test", "fig5_ablation_test.png", "Fig. 5: success on testing blocks"),
           ("novel", "ablation_novel.png", "success on novel objects"))  # (split, file, title)


def per_block_rates(rewards: dict[str, np.ndarray], objects: blocks.ObjectSet | None = None
                    ) -> dict[str, dict[int, float]]:
    """{variant: {block id: success rate over all seeds and episodes}} (default: catalog)."""
    ids = rewards["_block_ids"]
    objs = (objects or blocks.load()).blocks
    return {v: {b.id: float(rewards[v][:, ids == b.id].mean()) for b in objs}
            for v in rewards if not v.startswith("_")}


def plot(rates: dict[str, dict[int, float]], split: str, path: Path, title: str,
         objects: blocks.ObjectSet | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    objects = objects or blocks.load()
    ids = objects.split_ids(split)
    variants = list(rates)
    width = 0.8 / len(variants)
    fig, ax = plt.subplots(figsize=(max(6, 1.1 * len(ids) + 2), 3.6))
    x = np.arange(len(ids))
    for i, v in enumerate(variants):
        ax.bar(x + (i - (len(variants) - 1) / 2) * width, [100 * rates[v][b] for b in ids],
               width, label=LABELS.get(v, v))
    ax.set_xticks(x, [f"block_{b}\n{objects.block(b).name}" for b in ids], fontsize=8)
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(0, 105)
    ax.set_title(title)
    ax.legend(fontsize=7, ncol=len(variants), loc="upper center", bbox_to_anchor=(0.5, -0.25))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def markdown(summary: dict[str, Any], meta: dict[str, Any]) -> str:
    r = meta["eval_config"]["search"]["iterations"]
    lines = [f"# Ablation of WCE ({meta['run']}): R = {r}",
             "", f"{meta['seeds']} seed(s), {meta['episodes']} episodes per block; card: "
             f"{meta['card']}; commit: {meta['commit']}.", "", *evaluate.unfinished_note(meta),
             "| Variant | " + " | ".join(s.capitalize() for s in summary["splits"]) + " |",
             "|---|" + "---|" * len(summary["splits"])]
    for v in VARIANTS:
        if v in summary["splits"]["train"]:
            cells = [f"{100 * s[v]['seed_mean']:.2f} +- {100 * s[v]['ci95']:.2f}%"
                     for s in summary["splits"].values()]
            lines.append(f"| {LABELS.get(v, v)} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = cli.ArgumentParser(
        prog="python -m wce_mjx.ablate",
        description="Ablate WCE's enhancements on every block (paper Figs. 4, 5): WCE, CE, "
                    "w/o actor_init, w/o weighted_statistic, w/o record_best.")
    parsed = evaluate.parse_run_args(parser, argv)
    if isinstance(parsed, int):
        return parsed
    args, cfg, (env, nets, params, run_dir) = parsed
    t0 = time.time()
    rewards = evaluate.evaluate(env, nets, params, cfg, VARIANTS, devices=args.devices)
    summary = evaluate.summarise(rewards, objects=env.objects)
    seeds = int(rewards[VARIANTS[0]].shape[0])
    meta = evaluate.meta_for(run_dir, cfg, seeds, time.time() - t0, params.get("trained"))
    out_dir = Path(args.out) if args.out else runs.RESULTS / run_dir.name
    md = markdown(summary, meta)
    evaluate.write_results(out_dir, "ablation", summary, meta, md, rewards)
    rates = per_block_rates(rewards, env.objects)
    r = cfg.search.iterations
    written = []
    for split, name, title in FIGURES:
        if split in summary["splits"]:
            plot(rates, split, out_dir / name, f"{title} (R = {r})", env.objects)
            written.append(name)
    print(md)
    print(f"wrote {out_dir}/ablation.md, ablation.json, ablation_per_block.csv, "
          f"ablation_outcomes.npz, {', '.join(written)} ({time.time() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
