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

from wce_mjx import evaluate, figures, report, stats
from wce_mjx.config import EvalConfig

VARIANTS = ("DDPG-WCE", "CE", "w/o actor_init", "w/o weighted_statistic", "w/o record_best")
FIGURES = (("train", "fig4_ablation_train.png", "Fig. 4: success on training blocks"),
           ("test", "fig5_ablation_test.png", "Fig. 5: success on testing blocks"),
           ("novel", "ablation_novel.png", "success on novel objects"))  # (split, file, title)


def write(out_dir: Path, rewards: dict[str, np.ndarray], objects: Any, cfg: EvalConfig,
          meta: dict[str, Any]) -> tuple[str, list[str]]:
    """The ablation's files in `out_dir` from the rewards [S, E] of every variant (and
    `_block_ids`): ablation.{md,json}, ablation_per_block.csv, ablation_outcomes.npz and a
    bar chart per split present (FIGURES). Returns (the markdown, the figures' file names)."""
    summary = stats.summarise(rewards, objects=objects)
    md = report.ablation_markdown(summary, meta)
    report.write_results(out_dir, "ablation", summary, meta, md, rewards)
    rates = stats.per_block_rates(rewards, objects)
    written = []
    for split, name, title in FIGURES:
        if split in summary["splits"]:
            figures.ablation_bars(rates, split, out_dir / name,
                                  f"{title} (R = {cfg.search.iterations})", objects)
            written.append(name)
    return md, written


def main(argv: list[str] | None = None) -> int:
    cmd = evaluate.run_command(
        "python -m wce_mjx.ablate",
        "Ablate WCE's enhancements on every block (paper Figs. 4, 5): WCE, CE, w/o "
        "actor_init, w/o weighted_statistic, w/o record_best.")
    return cmd.run(_main, argv)


def _main(args: Any) -> int:
    cfg, (env, nets, params, run_dirs) = evaluate.parse_run(args)
    t0 = time.time()
    rewards = evaluate.evaluate(env, nets, params, cfg, VARIANTS, devices=args.devices)
    meta = report.meta_for(run_dirs, cfg, params, time.time() - t0, env.config.impl,
                           env.config.objects)
    out = evaluate.out_dir(args, run_dirs)
    md, written = write(out, rewards, env.objects, cfg, meta)
    print(md)
    print(f"wrote {out}/ablation.md, ablation.json, ablation_per_block.csv, "
          f"ablation_outcomes.npz, {', '.join(written)} ({time.time() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
