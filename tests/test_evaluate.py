"""Evaluation statistics, and evaluate / ablate / figures end to end on a tiny smoke run."""

import json

import numpy as np
import pytest

from wce_mjx import ablate, blocks, evaluate, evaluator, figures, report, stats
from wce_mjx.config import ConfigError, EvalConfig, SearchConfig


def test_interval_formula_matches_paper():
    # paper: 62.91% over 1100 test episodes -> +- 2.85%; 97.57% over 700 -> +- 1.14%
    assert 100 * stats.ci95(0.6291, 1100) == pytest.approx(2.85, abs=0.01)
    assert 100 * stats.ci95(0.9757, 700) == pytest.approx(1.14, abs=0.01)
    assert stats.ci95(0.0, 100) == 0.0


def test_mcnemar_exact():
    a = np.array([1, 1, 1, 1, 0, 0, 0, 0, 1, 1], bool)
    b = np.array([1, 1, 0, 0, 0, 0, 0, 0, 1, 1], bool)
    r = stats.mcnemar_exact(a, b)
    assert (r["a_only"], r["b_only"], r["discordant"]) == (2, 0, 2)
    assert r["p_value"] == pytest.approx(0.5)  # 2 * (1/2)^2
    assert stats.mcnemar_exact(a, a)["p_value"] == 1.0
    # 10 vs 0 discordant: p = 2 / 2^10
    x = np.r_[np.ones(10), np.zeros(5)].astype(bool)
    assert stats.mcnemar_exact(x, np.zeros(15, bool))["p_value"] == pytest.approx(2 / 1024)


def test_search_configs_of_approaches():
    base = SearchConfig(iterations=5, population=32)
    ce = evaluator.search_config(base, "CE")
    assert (ce.actor_init, ce.weighted, ce.record_best) == (False, False, False)
    assert (ce.iterations, ce.population) == (5, 32)
    w = evaluator.search_config(base, "DDPG-WCE")
    assert (w.actor_init, w.weighted, w.record_best) == (True, True, True)


def test_summarise_pairs_and_splits():
    ids = np.repeat(np.arange(1, 19), 4)
    rng = np.random.default_rng(0)
    r = {"_block_ids": ids, "DDPG": rng.integers(0, 2, (2, 72)).astype(float),
         "DDPG-WCE": rng.integers(0, 2, (2, 72)).astype(float)}
    s = stats.summarise(r, blocks.paper())
    tr = s["splits"]["train"]["DDPG"]
    m = np.isin(ids, blocks.paper().train_ids)
    assert tr["episodes_per_seed"] == 7 * 4
    assert tr["rate"] == pytest.approx(r["DDPG"][:, m].mean())
    assert tr["per_seed"] == pytest.approx(list(r["DDPG"][:, m].mean(1)))
    assert "paired_vs_DDPG-WCE" in s["splits"]["test"]["DDPG"]
    assert len(s["per_block"]) == 18 * 2 * 2


def test_sl_with_fewer_seeds_is_paired_over_its_seeds():
    ids = np.repeat(np.arange(1, 19), 4)
    rng = np.random.default_rng(1)
    r = {"_block_ids": ids, "SL": rng.integers(0, 2, (1, 72)).astype(float),
         "DDPG-WCE": rng.integers(0, 2, (3, 72)).astype(float)}
    s = stats.summarise(r, blocks.paper())
    te = s["splits"]["test"]
    m = stats.split_mask(ids, "test", blocks.paper())
    assert te["SL"]["seeds"] == 1 and te["DDPG-WCE"]["seeds"] == 3
    assert te["SL"]["paired_vs_DDPG-WCE"] == stats.mcnemar_exact(r["SL"][:, m],
                                                                    r["DDPG-WCE"][:1, m])
    md = report.table1_markdown(s, {"seeds": 3})
    assert "SL 1 (paired over those)" in md


@pytest.mark.optimized
def test_evaluate_ablate_figures_end_to_end(finished_run, tmp_path):
    out = tmp_path / "results"
    args = ["--run", str(finished_run), "--episodes", "1", "--out", str(out)]
    assert evaluate.main(args) == 0
    data = json.loads((out / "table1.json").read_text())
    assert set(data["splits"]["test"]) == set(evaluate.APPROACHES)
    assert data["meta"]["episodes"] == 1
    assert (out / "table1.md").read_text().count("|") > 20
    assert len((out / "table1_per_block.csv").read_text().splitlines()) == 1 + 18 * 5
    outcomes = report.load_outcomes(out / "table1_outcomes.npz")  # every episode, for pairing
    assert set(outcomes) == set(evaluate.APPROACHES) | {"_block_ids"}
    assert outcomes["DDPG"].shape == (data["meta"]["seeds"], 18)
    again = stats.summarise(outcomes, blocks.paper())
    assert again["splits"]["test"]["DDPG"]["rate"] == pytest.approx(
        data["splits"]["test"]["DDPG"]["rate"])
    assert ablate.main(args) == 0
    for f in ("ablation.json", "ablation.md", "ablation_per_block.csv",
              "fig4_ablation_train.png", "fig5_ablation_test.png"):
        assert (out / f).stat().st_size > 0, f
    assert figures.main(["--run", str(finished_run), "--out", str(out)]) == 0
    for f in ("fig1_q_map.png", "fig2_ce_vs_wce.png", "training_curves.png"):
        assert (out / f).stat().st_size > 1000, f


def test_fig2_wce_mean_closer_to_optimum(tmp_path):
    d = figures.fig2(tmp_path / "fig2.png")
    assert d["wce_dist"] < d["ce_dist"]


def test_bad_eval_input(capsys, finished_run):
    with pytest.raises(SystemExit):
        evaluate.main(["--run", str(finished_run), "--episodes", "0"])
    assert "episodes" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        evaluate.main(["--run", str(finished_run), "--approaches", "DDPG,XYZ"])
    assert "XYZ" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="search.elites"):
        EvalConfig(search=SearchConfig(population=4, elites=9)).validate()


def test_table1_says_when_it_is_a_smoke_test():
    empty = {"splits": {"train": {}, "test": {}}}
    assert "smoke test, not a result" in report.table1_markdown(empty, {"episodes": 2})
    assert "smoke test" not in report.table1_markdown(empty, {"episodes": 100})
