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

from wce_mjx import cli, evaluate, figures, report, runs, stats

VARIANTS = ("DDPG-WCE", "CE", "w/o actor_init", "w/o weighted_statistic", "w/o record_best")
FIGURES = (("train", "fig4_ablation_train.png", "Fig. 4: success on training blocks"),
           ("test", "fig5_ablation_test.png", "Fig. 5: success on testing blocks"),
           ("novel", "ablation_novel.png", "success on novel objects"))  # (split, file, title)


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
    summary = stats.summarise(rewards, objects=env.objects)
    seeds = int(rewards[VARIANTS[0]].shape[0])
    meta = report.meta_for(run_dir, cfg, seeds, time.time() - t0, params.get("trained"))
    out_dir = Path(args.out) if args.out else runs.RESULTS / run_dir.name
    md = report.ablation_markdown(summary, meta)
    report.write_results(out_dir, "ablation", summary, meta, md, rewards)
    rates = stats.per_block_rates(rewards, env.objects)
    r = cfg.search.iterations
    written = []
    for split, name, title in FIGURES:
        if split in summary["splits"]:
            figures.ablation_bars(rates, split, out_dir / name, f"{title} (R = {r})",
                                  env.objects)
            written.append(name)
    print(md)
    print(f"wrote {out_dir}/ablation.md, ablation.json, ablation_per_block.csv, "
          f"ablation_outcomes.npz, {', '.join(written)} ({time.time() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
