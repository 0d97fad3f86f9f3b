"""A run's parameters load from its config, networks and checkpoints alone (wce_mjx.params)."""

import json
import shutil

import jax
import numpy as np
import pytest

from wce_mjx import checkpoints, params, train


def _copy(run_dir, dest, what=("config.json", "checkpoints")):
    dest.mkdir()
    for name in what:
        src = run_dir / name
        (shutil.copytree if src.is_dir() else shutil.copy)(src, dest / name)
    return dest


def test_checkpoint_only_run_loads_the_trained_state_parameters(finished_run, tmp_path):
    """No export/: each phase's parameters, read alone from its newest checkpoint, are the
    arrays of the whole training state restored with the trainer's own abstract state."""
    run = _copy(finished_run, tmp_path / "run")
    loaded = params.load(run)
    assert loaded["trained"] == {"ddpg": [64, 64], "sl": [32, 32]}
    cfg = loaded["config"]
    _, _, phases = train.build(cfg)
    for phase in phases:
        whole = jax.eval_shape(phase.init, train.seed_keys(cfg, phase.name))
        _, state = checkpoints.restore(run / "checkpoints" / phase.name, whole)
        want = ({"actor": state.agent.actor, "critic": state.agent.critic}
                if phase.name == "ddpg" else {"sl": state.params})
        for key, tree in want.items():
            assert (jax.tree_util.tree_structure(loaded[key])
                    == jax.tree_util.tree_structure(tree)), key
            for x, y in zip(jax.tree_util.tree_leaves(loaded[key]),
                            jax.tree_util.tree_leaves(tree), strict=True):
                np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
        assert params.abstract(cfg, phase.name) == jax.tree_util.tree_map(
            lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), want)


def test_networks_of_another_shape_do_not_load(finished_run, tmp_path):
    run = _copy(finished_run, tmp_path / "run")
    cfg = json.loads((run / "config.json").read_text())
    cfg["net"]["hidden"] = [64, 32]
    (run / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(checkpoints.CheckpointError, match="does not match"):
        params.load(run)


def test_a_run_without_ddpg_parameters_says_so(finished_run, tmp_path):
    run = _copy(finished_run, tmp_path / "run", what=("config.json",))
    with pytest.raises(checkpoints.CheckpointError, match="no checkpoint folder"):
        params.load(run)

