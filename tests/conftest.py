"""Shared test settings and fixtures: CPU, small images. `slow` tests run with `make test-slow`."""

import dataclasses
import os
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# One persistent compilation cache for the session: tests that build the same program (the
# tiny run's chunks, a grasp of the same model) compile it once. Keys are exact (HLO, flags,
# versions), so a hit is the same executable.
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", tempfile.mkdtemp(prefix="wce-jax-cache-"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")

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


@pytest.fixture(scope="session")
def finished_run(tmp_path_factory):
    """A whole tiny run, trained without interruption (shared by evaluate/ablate tests)."""
    run_dir = tmp_path_factory.mktemp("runs") / "straight"
    summary = train.train(tiny_cfg(), run_dir)
    assert not summary.get("stopped")
    return run_dir


