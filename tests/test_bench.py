"""The benchmarks' training configs are valid (they are built only on a GPU machine, where a
bad one would cost a device call), for the paper scale and --quick."""

import dataclasses

import pytest

from wce_mjx.bench import scaling
from wce_mjx.bench import train as bench_train


@pytest.mark.parametrize("quick", [True, False])
def test_benchmark_training_configs_validate(quick):
    base = bench_train.base_config(quick)
    base.validate()
    for seeds, seed_vmap in ((1, 0), (5, 0), (5, 1)):
        dataclasses.replace(base, seeds=seeds, seed_vmap=seed_vmap).validate()
    for seeds in (1, 2, 4, 8):
        scaling.train_config(seeds, quick).validate()
    if not quick:
        assert base.env.camera.image_size == 128 and base.ddpg.batch_size == 256
