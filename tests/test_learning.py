"""The capability that must not regress: the default critic learns where to grasp (slow).

A shortened version of `experiments/learning_check.py` (the paper's workspace scaled down to
2 CPU cores): after 1,280 iterations the critic ranks uniform random grasps at held-out
placements far above chance. The paper's critic stayed at AUC ~0.5 in the same setting.
"""

import dataclasses
import json

import pytest

from wce_mjx import train
from wce_mjx.config import CameraConfig, DDPGConfig, EnvConfig, NetworkConfig, TrainConfig


@pytest.mark.slow
def test_default_critic_learns_to_rank_held_out_grasps(tmp_path):
    cfg = TrainConfig(
        preset="smoke", seeds=1, chunk=320, checkpoint_every=1280, train_sl=False,
        eval_every=1280, eval_episodes=1, eval_auc_grasps=500,
        env=EnvConfig(camera=CameraConfig(image_size=32, fovy_deg=24)),
        net=dataclasses.replace(NetworkConfig(), crop_px=16),
        ddpg=DDPGConfig(iterations=1280, batch_size=32, buffer_size=1024, prefill=512,
                        num_envs=32, per_beta_iters=1280, eps_iters=1280, sigma_iters=1280))
    assert cfg.net.critic == "glimpse"  # the default is what this test protects
    train.train(cfg, tmp_path / "run")
    evals = [json.loads(x) for x in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()
             if json.loads(x)["phase"] == "eval"]
    assert evals and evals[-1]["critic_auc"] >= 0.9, evals
