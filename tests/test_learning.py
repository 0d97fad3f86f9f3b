"""The capability that must not regress: the default critic learns where to grasp (slow).

A shortened run of the `cpu` preset (the learning check's scaled-down paper workspace,
`experiments/learning_check.py`): after 1,280 iterations the critic ranks uniform random
grasps at held-out placements far above chance. The paper's critic stayed at AUC ~0.5 in the
same setting.
"""

import dataclasses
import json

import pytest

from wce_mjx import train


@pytest.mark.slow
def test_default_critic_learns_to_rank_held_out_grasps(tmp_path):
    cpu = train.PRESETS["cpu"]()
    cfg = dataclasses.replace(cpu, checkpoint_every=1280, eval_every=1280, eval_episodes=1,
                              eval_auc_grasps=500,
                              ddpg=dataclasses.replace(cpu.ddpg, iterations=1280))
    cfg.validate()
    assert cfg.net.critic == "glimpse"  # the default is what this test protects
    train.train(cfg, tmp_path / "run")
    evals = [json.loads(x) for x in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()
             if json.loads(x)["phase"] == "eval"]
    assert evals and evals[-1]["critic_auc"] >= 0.9, evals
