"""The CPU A/B summary (`wce_mjx.lab.ab`): its exact test and its success count."""

import json

import pytest

from wce_mjx.lab import ab


def test_fisher_exact_matches_known_tables():
    # Fisher's tea tasting: 3 of 4 against 1 of 4, two-sided p = 34 / 70
    assert ab.fisher_exact(3, 4, 1, 4) == pytest.approx(34 / 70)
    assert ab.fisher_exact(4, 4, 0, 4) == pytest.approx(2 / 70)
    assert ab.fisher_exact(2, 4, 2, 4) == pytest.approx(1.0)
    assert ab.fisher_exact(3, 4, 1, 4) == pytest.approx(ab.fisher_exact(1, 4, 3, 4))
    assert ab.fisher_exact(30, 100, 10, 100) < 1e-3


def test_late_success_counts_only_grasps_after_the_schedules(tmp_path):
    recs = [{"phase": "ddpg", "iteration": it, "explore_reward": r}
            for it, r in ((320, 0.5), (640, 0.25), (960, 0.125))]
    recs.insert(1, {"phase": "eval", "iteration": 320, "actor_success": 1.0})
    path = tmp_path / "metrics.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in recs))
    assert ab.late_success(path, 320) == (80 + 40, 640)
    assert ab.late_success(path, 0) == (160 + 80 + 40, 960)


def test_missing_arm_is_a_clear_error(tmp_path, capsys):
    assert ab.main(["compare", str(tmp_path), "a", "b"]) == 1
    assert "missing" in capsys.readouterr().err


def test_windows_split_the_late_grasps(tmp_path):
    recs = [{"phase": "ddpg", "iteration": 320 * i, "explore_reward": 0.25 * (i % 2)}
            for i in range(1, 7)]  # 6 chunks of 320
    path = tmp_path / "metrics.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in recs))
    rows, md = ab.windows(path, 640, 640)
    assert [r["iterations"] for r in rows] == [[641, 1280], [1281, 1920]]
    assert [(r["successes"], r["grasps"]) for r in rows] == [(80, 640), (80, 640)]
    assert "| 641-1,280 | 80/640 = 12.50% |" in md
