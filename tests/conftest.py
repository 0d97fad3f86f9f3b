"""Shared test settings and fixtures: CPU, small images. `slow` tests run with `make test-slow`."""

import dataclasses
import os
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# One persistent compilation cache for the session, shared by pytest-xdist's workers (`make
# test` runs two): tests that build the same program (the tiny run's chunks, a grasp of the
# same model) compile it once. Keys are exact (HLO, flags, versions), so a hit is the same
# executable. A size limit turns on JAX's file lock, so workers write entries safely.
_run = os.environ.get("PYTEST_XDIST_TESTRUNUID")  # the same in every worker of one run
if _run:
    _cache = os.path.join(tempfile.gettempdir(), f"wce-jax-cache-{_run}")
    os.makedirs(_cache, exist_ok=True)
else:
    _cache = tempfile.mkdtemp(prefix="wce-jax-cache-")
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", _cache)
os.environ.setdefault("JAX_COMPILATION_CACHE_MAX_SIZE", str(16 << 30))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")
# XLA's CPU fusion emitters (the default) compile the suite's unoptimised programs up to
# about twice as slowly as the emitters before them; fully optimised ones (`optimized`
# tests, shared fixtures) compile slower with the older emitters, a smaller cost
# (BENCHMARKS.md, "The test suite"). The older emitters compute the same programs, rounded
# differently in places: a program stays bit-identical to itself, while two programs equal
# in exact arithmetic may differ in the last bit.
if "xla_cpu_use_fusion_emitters" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                               + " --xla_cpu_use_fusion_emitters=false").strip()

import jax  # noqa: E402
import pytest  # noqa: E402

from wce_mjx import train  # noqa: E402
from wce_mjx.config import TrainConfig  # noqa: E402


def tiny_cfg(**kw) -> TrainConfig:
    """The smoke preset, shortened further for tests (validated)."""
    cfg = train.PRESETS["smoke"]()
    cfg = dataclasses.replace(cfg, chunk=16, checkpoint_every=32, eval_every=32, eval_episodes=1,
                              ddpg=dataclasses.replace(cfg.ddpg, iterations=64),
                              sl=dataclasses.replace(cfg.sl, iterations=32))
    cfg = dataclasses.replace(cfg, **kw)
    cfg.validate()
    return cfg


@pytest.fixture(autouse=True)
def _compile_effort(request):
    """A test compiles with most XLA optimisations off (`jax_disable_most_optimizations`): on
    a CPU most of the suite's time is compiling, not running (BENCHMARKS.md, "The test
    suite"), and every check holds either way. Tests marked `optimized` run long programs and
    compile fully, as do fixtures shared beyond one test (set up before this one)."""
    jax.config.update("jax_disable_most_optimizations",
                      request.node.get_closest_marker("optimized") is None)
    yield
    jax.config.update("jax_disable_most_optimizations", False)


@pytest.fixture(scope="session")
def finished_run(tmp_path_factory):
    """A whole tiny run, trained without interruption (shared by evaluate/ablate tests)."""
    run_dir = tmp_path_factory.mktemp("runs") / "straight"
    summary = train.train(tiny_cfg(), run_dir)
    assert not summary.get("stopped")
    return run_dir




def pytest_collection_modifyitems(config, items):
    """The tests of the shared tiny run go to one pytest-xdist worker (`--dist loadgroup`),
    which trains it once. test_reproduce's pipeline tests join them (marked with the same
    group): their seeds' runs have the tiny run's programs (`train.program_config`), which
    the smoke preset's host callbacks (C MuJoCo) keep out of the persistent cache, so only
    the same process reuses them (`train.build`)."""
    for item in items:
        if "finished_run" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.xdist_group("finished_run"))
