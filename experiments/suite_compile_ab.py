"""Compile seconds of two of the test suite's programs under the XLA_FLAGS given, in a fresh
process each (no persistent cache), at both of the suite's optimisation levels.

    python experiments/suite_compile_ab.py 3 "" "--xla_cpu_use_fusion_emitters=false"

argv: repetitions, then one XLA_FLAGS string per arm. The programs: the DDPG chunk of
tests/test_ddpg.py's seed-vmap check (3 seeds, 3 rounds of the tiny SpotTask trainer) and MJX's
`env.batch_grasp` of 4 worlds on the catalog (16-pixel camera). Prints a row per process and
writes experiments/results/suite-compile-emitters/ab.json. tests/conftest.py chose its
XLA_FLAGS with it (BENCHMARKS.md, "The test suite").
"""
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, os, sys, time
sys.path.insert(0, sys.argv[1])
import jax, jax.numpy as jnp
jax.config.update("jax_enable_compilation_cache", False)
jax.config.update("jax_disable_most_optimizations", sys.argv[2] == "off")
from tests.test_ddpg import SMALL, TINY, SpotTask
from wce_mjx import ddpg, env as E
from wce_mjx.config import CameraConfig, EnvConfig
from wce_mjx.networks import make_networks
task = SpotTask()
tr = ddpg.make_trainer(SMALL, make_networks(TINY, task.obs_shape, 3, "probability"), task)
keys = jnp.stack([jax.random.PRNGKey(s) for s in (3, 4, 5)])
lo = jax.jit(jax.vmap(lambda k: tr.chunk(tr.init(k), 3)[0])).lower(keys)
t = time.perf_counter(); lo.compile(); ddpg_s = time.perf_counter() - t
env = E.GraspEnv(EnvConfig(camera=CameraConfig(image_size=16)))
st = E.State(block_id=jnp.zeros(4, jnp.int32), pose=jnp.tile(jnp.array([0.0, 0.0, 0.3]), (4, 1)))
lo = E.batch_grasp.lower(env, st, jnp.zeros((4, 3)))
t = time.perf_counter(); lo.compile(); grasp_s = time.perf_counter() - t
print(json.dumps({"ddpg_chunk_s": round(ddpg_s, 2), "batch_grasp_s": round(grasp_s, 2)}))
"""


def main() -> int:
    reps, arms = int(sys.argv[1]), sys.argv[2:]
    rows = []
    for _ in range(reps):
        for opt in ("off", "on"):
            for flags in arms:
                env = dict(os.environ, XLA_FLAGS=flags, JAX_PLATFORMS="cpu")
                r = subprocess.run([sys.executable, "-c", CHILD, str(ROOT), opt], env=env,
                                   capture_output=True, text=True, check=True)
                row = {"xla_flags": flags, "optimisations": opt,
                       **json.loads(r.stdout.strip().splitlines()[-1])}
                print(row, flush=True)
                rows.append(row)
    out = ROOT / "experiments" / "results" / "suite-compile-emitters"
    out.mkdir(parents=True, exist_ok=True)
    (out / "ab.json").write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
