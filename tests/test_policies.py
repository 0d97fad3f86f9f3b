"""The policies shipped in experiments/policies/ load on a CPU from a fresh clone, with the
shapes their config gives, and predict what they predicted when they were shipped."""

import importlib.util
import json
from pathlib import Path

import jax
import numpy as np
import pytest

from wce_mjx import params

ROOT = Path(__file__).resolve().parents[1]
POLICIES = sorted(p for p in (ROOT / "experiments" / "policies").glob("*")
                  if (p / "check.json").exists())


def _ship_module():
    spec = importlib.util.spec_from_file_location("ship_policy",
                                                  ROOT / "experiments" / "ship_policy.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_a_policy_is_shipped():
    assert POLICIES, "experiments/policies/ holds no policy with a check.json"


@pytest.mark.parametrize("policy", POLICIES, ids=lambda p: p.name)
def test_shipped_policy_loads_and_predicts_its_recorded_action(policy):
    loaded = params.load_runs([policy])
    assert not (policy / "checkpoints").exists()  # the export alone: what a clone gets
    cfg = loaded["config"]
    assert loaded["trained"]["ddpg"][0] == loaded["trained"]["ddpg"][1]  # trained to the end
    for phase in params.phases(cfg):
        if phase == "sl" and "sl" not in loaded:
            continue
        want = params.abstract(cfg, phase, loaded["nets"])
        for key, tree in want.items():
            got = jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype),
                                         loaded[key])
            assert got == tree, (policy.name, key)
    recorded = json.loads((policy / "check.json").read_text())
    now = _ship_module().probe(policy)
    assert now["block_id"] == recorded["block_id"] and now["seeds"] == recorded["seeds"]
    np.testing.assert_allclose(now["pose"], recorded["pose"], atol=1e-6)
    np.testing.assert_allclose(now["actions"], recorded["actions"], atol=1e-4)
    np.testing.assert_allclose(now["q"], recorded["q"], atol=1e-4)
