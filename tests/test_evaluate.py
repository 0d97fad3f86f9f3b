"""Evaluation statistics, and evaluate / ablate / figures end to end on a tiny smoke run."""

import json

import jax
import numpy as np
import pytest

from wce_mjx import ablate, evaluate, evaluator, figures, report, stats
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
    from wce_mjx import blocks

    ids = np.repeat(np.arange(1, 19), 4)
    rng = np.random.default_rng(0)
    r = {"_block_ids": ids, "DDPG": rng.integers(0, 2, (2, 72)).astype(float),
         "DDPG-WCE": rng.integers(0, 2, (2, 72)).astype(float)}
    s = stats.summarise(r)
    tr = s["splits"]["train"]["DDPG"]
    m = np.isin(ids, blocks.TRAIN_IDS)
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
    s = stats.summarise(r)
    te = s["splits"]["test"]
    m = stats.split_mask(ids, "test")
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
    assert stats.summarise(outcomes)["splits"]["test"]["DDPG"]["rate"] == pytest.approx(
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


def _seed_copy(finished_run, dest, seed, **changes):
    """The tiny run copied as if it had trained seed `seed` (same parameters), with its config
    changed by `changes` (section -> {field: value}, or field: value)."""
    import shutil

    shutil.copytree(finished_run, dest)
    cfg = json.loads((dest / "config.json").read_text())
    cfg["seed"] = seed
    for k, v in changes.items():
        if isinstance(v, dict):
            cfg[k].update(v)
        else:
            cfg[k] = v
    (dest / "config.json").write_text(json.dumps(cfg))
    return dest


@pytest.mark.optimized
def test_seeds_of_separate_runs_are_evaluated_together(finished_run, tmp_path, capsys):
    """Two runs of one experiment (seeds 0 and 1) load as one 2-seed run, each seed the
    parameters of its own run, and evaluate to each run's own outcomes; runs of another
    experiment, or that share a seed, are refused before anything compiles."""
    other = _seed_copy(finished_run, tmp_path / "seed1", 1, run_name="tiny-seed1")
    env, nets, both, dirs = evaluate.load(f"{finished_run},{other}")
    assert dirs == (finished_run, other) and both["seeds"] == [0, 1]
    assert both["sl_seeds"] == [0, 1] and both["trained"] == {"ddpg": [64, 64], "sl": [32, 32]}
    one = evaluate.load(str(finished_run))[2]
    for k in ("actor", "critic", "sl"):
        for x, y in zip(jax.tree_util.tree_leaves(both[k]), jax.tree_util.tree_leaves(one[k]),
                        strict=True):
            assert x.shape == (2, *y.shape[1:])
            np.testing.assert_array_equal(np.asarray(x[1]), np.asarray(y[0]))
    cfg = EvalConfig(episodes=1)
    r2 = evaluate.evaluate(env, nets, both, cfg, ("DDPG", "DDPG-WCE"), progress=False)
    r1 = evaluate.evaluate(env, nets, one, cfg, ("DDPG", "DDPG-WCE"), progress=False)
    for a in ("DDPG", "DDPG-WCE"):
        np.testing.assert_array_equal(r2[a], np.concatenate([r1[a], r1[a]]))
    meta = report.meta_for(dirs, cfg, both, 0.0)
    assert meta["run"] == f"{finished_run.name}+seed1" and meta["seed_ids"] == [0, 1]
    assert "2 seed(s) (0, 1) from the runs" in report.table1_markdown(
        stats.summarise(r2), meta)

    with pytest.raises(ConfigError, match="seed"):  # the same seed twice
        evaluate.load(f"{finished_run},{_seed_copy(finished_run, tmp_path / 'again', 0)}")
    wider = _seed_copy(finished_run, tmp_path / "wider", 2, net={"hidden": [64, 32]})
    with pytest.raises(ConfigError, match="net.hidden"):
        evaluate.load(f"{finished_run},{wider}")
    with pytest.raises(SystemExit) as e:  # the command says so in one line, status 2
        evaluate.main(["--run", f"{finished_run},{wider}", "--episodes", "1"])
    assert e.value.code == 2 and "not a seed of the experiment" in capsys.readouterr().err


def test_evaluator_store_keeps_chunks_and_skips_them(tmp_path):
    """A chunk held by the store is not computed again; new chunks are saved as they end."""
    calls = []

    def fn(x):
        calls.append(int(x.shape[0]))
        return x * 2

    path = tmp_path / "store.npz"
    store = evaluator.ChunkStore(path)
    x = jax.numpy.arange(10.0)
    a = evaluator.chunked(fn, 10, 4, x, store=store.scope("double"))
    assert calls == [4, 4, 4] and path.exists()
    again = evaluator.ChunkStore(path)  # another process: read back from the file
    b = evaluator.chunked(fn, 10, 4, x, store=again.scope("double"))
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert calls == [4, 4, 4]
    seen = []
    fresh = evaluator.ChunkStore(None, before_chunk=seen.append)
    evaluator.chunked(fn, 10, 4, x, store=fresh.scope("double"))
    assert seen == ["double, items 0-4 of 10", "double, items 4-8 of 10",
                    "double, items 8-10 of 10"]
