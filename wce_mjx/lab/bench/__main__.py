"""`python -m wce_mjx.lab.bench` (`make bench`): run benchmarks, save JSON, rebuild BENCHMARKS.md.

    python -m wce_mjx.lab.bench                 # every benchmark, full size (meant for one GPU)
    python -m wce_mjx.lab.bench --quick         # small sizes: a smoke test on a CPU
    python -m wce_mjx.lab.bench world camera    # a subset
    python -m wce_mjx.lab.bench scaling         # 1, 2, 4, 8 devices (on a multi-GPU machine)
    python -m wce_mjx.lab.bench profile         # where a training chunk's device time goes
    python -m wce_mjx.lab.bench step            # where an MJX grasp episode's time goes
    python -m wce_mjx.lab.bench agree           # impl warp / jax (/ native) vs C MuJoCo outcomes
    python -m wce_mjx.lab.bench world step --impls jax,warp   # both MJX implementations
    python -m wce_mjx.lab.bench --markdown      # only rebuild BENCHMARKS.md from saved JSON

Results go to experiments/results/bench/<name>.json (or --out), each with card, date and
commit; BENCHMARKS.md's generated section is rebuilt from every JSON file there.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import sys
import time
import traceback
from pathlib import Path

from wce_mjx import cli
from wce_mjx.config import EnvConfig
from wce_mjx.lab.bench import report

NAMES = ("world", "camera", "search", "train")  # the default set (one GPU)
# by name only: multi-GPU scaling; training time breakdown; a profiler trace of the chunks;
# an MJX step's stages; outcome agreement of both MJX implementations with native MuJoCo;
# the CPU learning check's pieces (loop)
EXTRA = ("scaling", "overhead", "profile", "step", "agree", "loop")


def main(argv: list[str] | None = None) -> int:
    cmd = cli.Command(prog="python -m wce_mjx.lab.bench", description=__doc__,
                      formatter_class=argparse.RawDescriptionHelpFormatter)
    parser = cmd.parser
    parser.add_argument("names", nargs="*", choices=[*NAMES, *EXTRA, []], default=[],
                        help=f"benchmarks to run (default: {', '.join(NAMES)}; also "
                             f"{', '.join(EXTRA)})")
    parser.add_argument("--quick", action="store_true",
                        help="small sizes (CPU smoke test); results go to --out")
    parser.add_argument("--out", default=None,
                        help="folder for the JSON results (default experiments/results/bench; "
                             "with --quick, experiments/results/bench-quick)")
    parser.add_argument("--impls", default="jax",
                        help="the world's implementations (EnvConfig.impl) for the benchmarks "
                             "that take them (world, step, agree), comma-separated: jax, warp, "
                             "native")
    parser.add_argument("--markdown", action="store_true",
                        help="only rebuild BENCHMARKS.md from the saved JSON")
    return cmd.run(_main, argv)


def _main(args: argparse.Namespace) -> int:
    if args.markdown:
        report.render_markdown()
        print("rebuilt BENCHMARKS.md")
        return 0
    out = Path(args.out) if args.out else (
        report.DEFAULT_OUT.parent / "bench-quick" if args.quick else report.DEFAULT_OUT)
    impls = tuple(x for x in args.impls.split(",") if x)
    for k in impls:
        EnvConfig(impl=k).validate()  # a missing extra: one line, before any benchmark
    failed = []
    for name in args.names or NAMES:
        t0 = time.time()
        print(f"== bench {name} ({'quick' if args.quick else 'full'}) -> {out}", flush=True)
        try:
            run = importlib.import_module(f"wce_mjx.lab.bench.{name}").run
            kw = {"impls": impls} if "impls" in inspect.signature(run).parameters else {}
            run(args.quick, out, **kw)
        except Exception:  # one failing benchmark must not lose the others' results
            traceback.print_exc()
            failed.append(name)
        print(f"== bench {name} done in {time.time() - t0:.1f} s", flush=True)
    if out.resolve() == report.DEFAULT_OUT.resolve():
        report.render_markdown()
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
