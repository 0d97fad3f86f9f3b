"""`python -m wce_mjx.lab.ab`: summaries of the CPU A/Bs from their runs' metrics.jsonl. Each
arm is a small `python -m wce_mjx.train --preset smoke ...` run (its flags in the README of
its folder under experiments/results/cpu-*), diagnosed by `python -m wce_mjx.lab.diagnose
--run RUN --out RES/<arm> --episodes 30` (for `windows`, `--out RES`), with the run's
metrics.jsonl copied beside.

    python -m wce_mjx.lab.ab compare RES A B   # RES/summary.{json,md}
    python -m wce_mjx.lab.ab windows RES       # RES/windows.{json,md}

`compare`: each arm's folder `RES/<arm>/` holds its run's metrics.jsonl and diagnose.json
(`wce_mjx.lab.diagnose`); the collected-grasp success after the exploration schedules ended
(iterations past --late-after) with an exact two-sided Fisher test (the arms are independent
runs: nothing pairs their grasps), beside each actor's saturation and distances to the
block's COM. `windows`: one run's collected-grasp success per --width iterations after
--late-after.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

from wce_mjx import cli


def fisher_exact(a: int, n1: int, b: int, n2: int) -> float:
    """Two-sided exact test of a / n1 against b / n2 successes (independent samples): the
    total probability, under the hypergeometric null with the margins fixed, of tables as
    likely as or less likely than the one observed."""
    k, n = a + b, n1 + n2
    p = lambda x: math.comb(n1, x) * math.comb(n2, k - x) / math.comb(n, k)  # noqa: E731
    observed = p(a)
    return min(1.0, sum(p(x) for x in range(max(0, k - n2), min(k, n1) + 1)
                        if p(x) <= observed * (1 + 1e-9)))


def records(metrics: Path) -> list[dict[str, Any]]:
    """The lines of a run's metrics.jsonl."""
    return [json.loads(x) for x in metrics.read_text().splitlines()]


def late_success(metrics: Path | list[dict[str, Any]], late_after: int,
                 until: float = math.inf) -> tuple[int, int]:
    """(successes, grasps) collected by DDPG in the chunks that end after iteration
    `late_after` and at most at `until`, from the per-chunk mean `explore_reward` and the
    grasps per chunk (the iterations between log lines: one grasp per iteration).
    `metrics`: the metrics.jsonl file or its `records`."""
    recs = records(metrics) if isinstance(metrics, Path) else metrics
    recs = [r for r in recs if r["phase"] == "ddpg"]
    successes = grasps = 0
    for prev, r in zip([{"iteration": 0}, *recs], recs, strict=False):
        if late_after < r["iteration"] <= until:
            n = r["iteration"] - prev["iteration"]
            grasps += n
            successes += round(r["explore_reward"] * n)
    return successes, grasps


def summarise(res: Path, arms: list[str], label: str = "variant",
              late_after: int = 1280) -> tuple[dict[str, Any], str]:
    out: dict[str, Any] = {}
    for arm in arms:
        recs = records(res / arm / "metrics.jsonl")
        s, n = late_success(recs, late_after)
        last = [r for r in recs if r["phase"] == "ddpg"][-1]
        diag = json.loads((res / arm / "diagnose.json").read_text())["seeds"][0]
        out[arm] = {"late_grasps": n, "late_successes": s, "late_rate": s / max(n, 1),
                    "saturated_final": last.get("actor_saturated"), **diag}
    a, b = out[arms[0]], out[arms[1]]
    out["fisher_p"] = fisher_exact(a["late_successes"], a["late_grasps"],
                                   b["late_successes"], b["late_grasps"])
    lines = [f"| {label} | collected-grasp success, iterations past {late_after:,} | actor "
             "saturated (diagnose) | actor / best-uniform / uniform distance to COM (m) |",
             "|---|---|---|---|"]
    for arm in arms:
        o = out[arm]
        lines.append(f"| {arm} | {o['late_successes']}/{o['late_grasps']} = "
                     f"{100 * o['late_rate']:.2f}% | {100 * o['actor_saturated']:.0f}% | "
                     f"{o['actor_dist_to_com_m']:.3f} / {o['best_uniform_dist_to_com_m']:.3f} / "
                     f"{o['uniform_dist_to_com_m']:.3f} |")
    lines.append(f"\nFisher exact test, two-sided: p = {out['fisher_p']:.3g}.")
    return out, "\n".join(lines) + "\n"


def windows(metrics: Path, late_after: int, width: int) -> tuple[list[dict[str, Any]], str]:
    """Collected-grasp success per `width` iterations after `late_after`."""
    recs = records(metrics)
    end = max(r["iteration"] for r in recs)
    rows = []
    for lo in range(late_after, end, width):
        s, n = late_success(recs, lo, lo + width)
        rows.append({"iterations": [lo + 1, min(lo + width, end)], "grasps": n,
                     "successes": s, "rate": s / n if n else float("nan")})
    lines = ["| iterations | collected-grasp success |", "|---|---|"]
    lines += [f"| {r['iterations'][0]:,}-{r['iterations'][1]:,} | {r['successes']}/"
              f"{r['grasps']} = {100 * r['rate']:.2f}% |" for r in rows]
    return rows, "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    cmd = cli.Command(prog="python -m wce_mjx.lab.ab",
                      description="Summaries of the CPU A/Bs from their runs' metrics.jsonl "
                                  "(small wce_mjx.train runs, diagnosed by "
                                  "wce_mjx.lab.diagnose).")
    sub = cmd.parser.add_subparsers(dest="command", required=True)
    cmp = sub.add_parser("compare", help="two arms: late collected-grasp success, Fisher test "
                                         "-> RES/summary.{json,md}")
    cmp.add_argument("res", help="results folder with one subfolder per arm")
    cmp.add_argument("arms", nargs=2, help="the two arms' folder names (A B)")
    cmp.add_argument("--label", default="variant", help="the table's first column header")
    win = sub.add_parser("windows", help="one run's success per window of iterations "
                                         "-> RES/windows.{json,md}")
    win.add_argument("res", help="results folder holding the run's metrics.jsonl")
    win.add_argument("--width", type=int, default=1600, help="iterations per window")
    for p in (cmp, win):
        p.add_argument("--late-after", type=int, default=1280,
                       help="iteration after which the schedules have ended (default 1280)")
    return cmd.run(_main, argv)


def _main(args: Any) -> int:
    res = Path(args.res)
    if args.command == "windows":
        if not (res / "metrics.jsonl").exists():
            print(f"error: missing {res / 'metrics.jsonl'}", file=sys.stderr)
            return 1
        rows, md = windows(res / "metrics.jsonl", args.late_after, args.width)
        (res / "windows.json").write_text(json.dumps(rows, indent=2))
        (res / "windows.md").write_text(md)
        print(md, end="")
        return 0
    missing = [str(res / a / f) for a in args.arms for f in ("metrics.jsonl", "diagnose.json")
               if not (res / a / f).exists()]
    if missing:
        print(f"error: missing {', '.join(missing)}", file=sys.stderr)
        return 1
    out, md = summarise(res, args.arms, args.label, args.late_after)
    (res / "summary.json").write_text(json.dumps(out, indent=2))
    (res / "summary.md").write_text(md)
    print(md, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
