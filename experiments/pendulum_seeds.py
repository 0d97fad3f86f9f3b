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

from tests.pendulum import PendulumTask  # noqa: E402
from wce_mjx import ddpg  # noqa: E402
from wce_mjx.config import DDPGConfig, NetworkConfig  # noqa: E402
from wce_mjx.networks import make_networks  # noqa: E402


def main() -> int:
    iterations, first, end = (int(a) for a in sys.argv[1:4])
    task = PendulumTask()
    cfg = DDPGConfig(iterations=iterations, batch_size=128, buffer_size=50_000, prefill=1000,
                     num_envs=8, per_beta_iters=5000, eps_start=1.0, eps_end=1.0,
                     eps_iters=5000, sigma_start=0.5, sigma_end=0.1, sigma_iters=5000, l2=0.0,
                     actor_shift_m=0.0)
    nets = make_networks(NetworkConfig(hidden=(256, 256), critic="paper"), task.obs_shape, 1,
                         "value")
    tr = ddpg.make_trainer(cfg, nets, task)
    run = jax.jit(lambda s: tr.chunk(s, cfg.iterations // cfg.num_envs))
    for seed in range(first, end):
        state, _ = run(jax.jit(tr.init)(jax.random.PRNGKey(seed)))
        ret = task.evaluate(lambda o, st=state: nets.actor(st.agent.actor, o),
                            jax.random.PRNGKey(1), 32)
        print(f"XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r} iterations {iterations} "
              f"seed {seed}: mean return {float(ret):.1f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
