"""wce_mjx.lab.labels: SL's predefined grasps, grasped at Table I's placements."""

import numpy as np
import pytest

from wce_mjx import evaluator, sl
from wce_mjx.config import CameraConfig, EnvConfig, EvalConfig
from wce_mjx.env import GraspEnv
from wce_mjx.lab import labels


@pytest.fixture(scope="module")
def env():
    return GraspEnv(EnvConfig(camera=CameraConfig(image_size=16)))


def test_summaries_of_fabricated_outcomes(env):
    _, valid = sl.grasp_table(env.objects)
    g = valid.shape[1]
    ids = np.repeat(np.asarray(env.objects.ids), 2)
    used = valid[[env.objects.index(int(i)) for i in ids]].copy()
    success = np.zeros((len(ids), g))
    success[0, 0] = 1.0  # the cube (block 1): label 0 succeeds at its first placement only
    out = {r["block"]: r for r in labels.summarise(env, ids, success, used)}
    cube = out[1]
    n_labels = int(valid[0].sum())
    assert cube["placements"] == 2 and len(cube["label_success"]) == n_labels
    assert cube["label_success"][0] == 0.5 and cube["best_label_success"] == 0.5
    assert cube["mean_label_success"] == pytest.approx(1 / (2 * n_labels))
    assert cube["any_label_success"] == 0.5
    assert out[2]["any_label_success"] == 0.0


def test_a_centred_cube_label_grasps_and_shapes(env):
    ep = evaluator.make_episodes(env, EvalConfig(episodes=1), (1, 3))  # the cube and I3
    success, used = labels.label_outcomes(env, ep)
    _, valid = sl.grasp_table(env.objects)
    assert success.shape == used.shape == (2, valid.shape[1])
    assert not np.any(used & ~valid[[0, 2]])  # only the blocks' own labels are used
    assert success[0, 0] == 1.0  # grasping a lone cube at its centre lifts it
    assert np.isin(success, (0.0, 1.0)).all()  # every label grasped: a 0/1 reward each
