"""`python -m wce_mjx.lab.probe`: the critic trained alone on random grasps."""

import json

import numpy as np
import pytest

from wce_mjx import stats
from wce_mjx.lab import probe


def _auc_pairs(score, label):
    pos, neg = score[label > 0.5], score[label <= 0.5]
    wins = (pos[:, None] > neg[None, :]).sum() + 0.5 * (pos[:, None] == neg[None, :]).sum()
    return wins / (len(pos) * len(neg))


def test_roc_auc_matches_pairwise_count_with_ties():
    rng = np.random.default_rng(0)
    score = rng.integers(0, 5, 200).astype(float)  # many ties
    label = (rng.random(200) < 0.3).astype(float)
    assert stats.roc_auc(score, label) == pytest.approx(_auc_pairs(score, label), abs=1e-12)
    assert stats.roc_auc(label, label) == 1.0
    assert stats.roc_auc(-label, label) == 0.0
    assert np.isnan(stats.roc_auc(score, np.zeros(200)))


def test_critic_scores_log_losses():
    y = np.array([0.0, 0.0, 1.0, 0.0])
    q = np.array([0.1, 0.2, 0.9, 0.4])
    r = probe.critic_scores(q, y, base_rate=0.25)
    assert r["auc"] == 1.0 and r["q_mean"] == pytest.approx(0.4)
    assert r["log_loss"] == pytest.approx(-np.mean(np.log([0.9, 0.8, 0.9, 0.6])))
    assert r["base_rate_log_loss"] == pytest.approx(-np.mean(np.log([0.75, 0.75, 0.25, 0.75])))
    # predicting the base rate itself scores the base rate's loss
    flat = probe.critic_scores(np.full(4, 0.25), y, base_rate=0.25)
    assert flat["log_loss"] == pytest.approx(flat["base_rate_log_loss"]) and flat["auc"] == 0.5


def test_probe_end_to_end_small(tmp_path):
    """The probe's pipeline (collect, fit, held-out curve) on C MuJoCo, which compiles in a
    second where MJX's grasp takes ~20 s; the physics implementations have tests of their own."""
    out = tmp_path / "p"
    assert probe.main(["--grasps", "64", "--heldout", "32", "--steps", "4", "--eval_every",
                       "2", "--batch_size", "16", "--collect_batch", "32",
                       "--env.camera.image_size", "16", "--env.impl", "native",
                       "--out", str(out)]) == 0
    rep = json.loads((out / "probe.json").read_text())
    assert [r["step"] for r in rep["curve"]] == [2, 4]
    assert 0 <= rep["positives"] <= 64 and 0 <= rep["heldout_positives"] <= 32
    for r in rep["curve"]:
        assert np.isfinite(r["train_loss"]) and np.isfinite(r["heldout"]["log_loss"])


@pytest.mark.parametrize("argv,needle", [(["--batch_size", "0"], "batch_size"),
                                         (["--grasps", "8", "--batch_size", "16"], "batch_size"),
                                         (["--lr", "0"], "lr"),
                                         (["--success_share", "1"], "success_share")])
def test_bad_input(argv, needle, capsys):
    with pytest.raises(SystemExit):
        probe.main(argv)
    assert needle in capsys.readouterr().err
