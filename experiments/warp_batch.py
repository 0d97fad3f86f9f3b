"""MuJoCo Warp's outcomes against the number of worlds a call (`--env.impl warp`).

The I3 grasp of `bench world` (the predefined grasp at random placements; impl jax and
native MuJoCo lift it in every world) under jit(vmap(env.grasp)) at each batch size, with
the call's contact and constraint-row counts:

    python experiments/warp_batch.py --sizes 16,64,128,256,512 --graph warp

Prints one line per size: success, mean and least lift (m), the pool's contacts (nacon, all
worlds) and a world's most constraint rows (nefc), the overflow share and the call's time
(the first call at a size includes its compile).
"""
from __future__ import annotations

import argparse
import sys
import time

import jax
import numpy as np

from wce_mjx import env as E
from wce_mjx.config import WARP_GRAPHS, ConfigError, EnvConfig
from wce_mjx.lab.bench.world import i3_batch


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", default="16,64", help="worlds per call, comma-separated")
    p.add_argument("--graph", default="auto", choices=WARP_GRAPHS, help="EnvConfig.warp_graph")
    a = p.parse_args(argv)
    sizes = [int(x) for x in a.sizes.split(",") if x]
    if not sizes or min(sizes) < 1:
        p.error("--sizes: each must be >= 1")
    cfg = EnvConfig(impl="warp", warp_graph=a.graph)
    try:  # MuJoCo Warp importable, the graph mode runnable here: before any compile
        cfg.validate()
        env = E.GraspEnv(cfg)
    except ConfigError as e:
        p.error(str(e))
    f = jax.jit(jax.vmap(env.grasp))
    for n in sizes:
        s, act = i3_batch(env, n)
        t = time.time()
        r, info = f(s, act)
        r = np.asarray(r)
        print(f"{n} success {r.mean()} lift mean {float(np.mean(info['lift'])):.4f} min "
              f"{float(np.min(info['lift'])):.4f} nacon max {int(np.max(info['nacon']))} "
              f"nefc max {int(np.max(info['nefc']))} overflow "
              f"{float(np.mean(info['overflow']))} {time.time() - t:.1f}s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
