"""The learning check's training chunk as one program against its rounds' two halves
(collection, then updates) as two programs called in turn, on this machine.

    python experiments/round_split.py "" 4          # the cpu preset's world, 4 rounds
    python experiments/round_split.py "dict(max_contact_points=-1)" 4   # all contacts

argv: EnvConfig overrides of the cpu preset (a Python dict expression, "" for none), rounds.
Prints init, then per way the first call (compiles included) and the best of two calls, then
one collection half and one update half alone.
"""
import dataclasses
import sys
import time
from pathlib import Path

import jax

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from wce_mjx import train  # noqa: E402
from wce_mjx.lab.bench.train import pieces  # noqa: E402


def timed(fn, arg) -> float:
    t = time.perf_counter()
    jax.block_until_ready(fn(arg))
    return time.perf_counter() - t


def main() -> int:
    cfg = train.PRESETS["cpu"]()
    if len(sys.argv) > 1 and sys.argv[1]:
        cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, **eval(sys.argv[1])))
    rounds = int(sys.argv[2]) if len(sys.argv) > 2 else 4
    _, _, tr = pieces(cfg)
    t = time.perf_counter()
    state = jax.block_until_ready(jax.jit(tr.init)(jax.random.PRNGKey(0)))
    print(f"init {time.perf_counter() - t:.1f} s", flush=True)
    chunk = jax.jit(lambda s: tr.chunk(s, rounds))
    col, upd = jax.jit(tr.collect_round), jax.jit(tr.update_round)

    def halves(s):
        for _ in range(rounds):
            s, k, _m = col(s)
            s, _m = upd(s, k)
        return s

    for name, fn in (("halves", halves), ("chunk", chunk)):
        first = timed(fn, state)
        best = min(timed(fn, state) for _ in range(2))
        print(f"{name}: first {first:.1f} s, then {best:.2f} s for {rounds} rounds "
              f"({1e3 * best / rounds:.0f} ms a round)", flush=True)
    t = time.perf_counter()
    s, k, _ = col(state)
    jax.block_until_ready(s)
    tc = time.perf_counter() - t
    tu = timed(lambda a: upd(*a), (s, k))
    print(f"collect {1e3 * tc:.0f} ms, update {1e3 * tu:.0f} ms", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
