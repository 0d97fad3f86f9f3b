"""The slow Pendulum-v1 test's training (tests/test_ddpg.py::test_pendulum_v1_gymnax) at other
seeds and lengths: the mean return over 32 episodes of each seed.

    python experiments/pendulum_seeds.py 12000 0 4

argv: DDPG iterations, first seed, end seed. Compiled as the test suite compiles a test (most
XLA optimisations off); XLA_FLAGS as given (tests/conftest.py sets
--xla_cpu_use_fusion_emitters=false). Prints a line per seed.
"""
import os
import sys
from pathlib import Path

import jax

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
jax.config.update("jax_disable_most_optimizations", True)

from tests.pendulum import train_and_evaluate  # noqa: E402


def main() -> int:
    iterations, first, end = (int(a) for a in sys.argv[1:4])
    for seed in range(first, end):
        ret = train_and_evaluate(seed, iterations)
        print(f"XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r} iterations {iterations} "
              f"seed {seed}: mean return {ret:.1f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
