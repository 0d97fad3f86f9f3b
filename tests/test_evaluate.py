"""Evaluation statistics, and evaluate / ablate / figures end to end on a tiny smoke run."""

import csv
import dataclasses
import json

import jax
import numpy as np
import PIL.Image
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
    # past 1,023 discordant pairs (two seeds of Table I at paper scale): exact, no overflow;
    # 560 against 500 is about 1.84 sigma (normal approximation with continuity: p ~ 0.0703)
    a, b = np.zeros(1060, bool), np.zeros(1060, bool)
    a[:560], b[560:] = True, True
    r = stats.mcnemar_exact(a, b)
    assert r["discordant"] == 1060 and r["p_value"] == pytest.approx(0.0703, abs=0.003)
    assert stats.mcnemar_exact(a, ~a)["p_value"] == pytest.approx(r["p_value"])


def test_search_configs_of_approaches():
    base = SearchConfig(iterations=5, population=32)
    ce = evaluator.search_config(base, "CE")
    assert (ce.actor_init, ce.weighted, ce.record_best) == (False, False, False)
    assert (ce.iterations, ce.population) == (5, 32)
    w = evaluator.search_config(base, "DDPG-WCE")
    assert (w.actor_init, w.weighted, w.record_best) == (True, True, True)
    wide = evaluator.search_config(base, evaluator.WIDE)  # DDPG-WCE, searching wider
    assert (wide.actor_init, wide.weighted, wide.record_best) == (True, True, True)
    assert (wide.iterations, wide.population, wide.init_var) == (5, 256, 0.25)
    assert (wide.elites, wide.temperature, wide.kappa) == (base.elites, base.temperature, 0.0)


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


def _table_rows(md: str) -> dict[str, list[str]]:
    """A markdown table's body rows: {first cell: the other cells}."""
    rows = [ln.split("|")[1:-1] for ln in md.splitlines()
            if ln.startswith("| ") and not ln.startswith(("| Approach", "| Variant"))]
    return {r[0].strip(): [c.strip() for c in r[1:]] for r in rows}


def _rate_cell(outcomes: np.ndarray, mask: np.ndarray) -> str:
    """How a table cell starts: the seed-mean success rate (%) of outcomes [S, E][:, mask]."""
    return f"{100 * outcomes[:, mask].mean(axis=1).mean():.2f} +- "


def _assert_png_size(path, inches: tuple[float, float], dpi: int) -> None:
    """The PNG is a figure of `inches` (width, height) at `dpi` (to a pixel of rounding)."""
    size = PIL.Image.open(path).size
    assert all(abs(px - n * dpi) <= 1 for px, n in zip(size, inches, strict=True)), (path, size)


@pytest.mark.optimized
def test_evaluate_ablate_figures_end_to_end(finished_run, tmp_path):
    out = tmp_path / "results"
    args = ["--run", str(finished_run), "--episodes", "1", "--out", str(out)]
    assert evaluate.main(args) == 0
    paper = blocks.paper()  # the run's set
    data = json.loads((out / "table1.json").read_text())
    assert set(data["splits"]["test"]) == set(evaluate.APPROACHES)
    assert data["meta"]["episodes"] == 1
    outcomes = report.load_outcomes(out / "table1_outcomes.npz")  # every episode, for pairing
    assert set(outcomes) == set(evaluate.APPROACHES) | {"_block_ids"}
    assert outcomes["DDPG"].shape == (data["meta"]["seeds"], 18)
    ids = outcomes["_block_ids"]
    np.testing.assert_array_equal(ids, paper.ids)  # one episode per block, block-major
    masks = {s: stats.split_mask(ids, s, paper) for s in ("train", "test")}
    # Table I: one row per approach; ours from the outcomes, the paper's, the paired test
    rows = _table_rows((out / "table1.md").read_text())
    assert sorted(rows) == sorted(evaluate.APPROACHES)
    wce = outcomes["DDPG-WCE"]
    for a, cells in rows.items():
        assert cells[0].startswith(_rate_cell(outcomes[a], masks["train"])), (a, cells)
        assert cells[1].startswith(_rate_cell(outcomes[a], masks["test"])), (a, cells)
        p = report.PAPER_TABLE1[a]
        assert cells[2:4] == [f"{p[0]:.2f} +- {p[1]:.2f}%", f"{p[2]:.2f} +- {p[3]:.2f}%"]
        for split, m in masks.items():
            assert data["splits"][split][a]["rate"] == pytest.approx(outcomes[a][:, m].mean())
        if a != "DDPG-WCE":
            k = min(len(outcomes[a]), len(wce))
            t = stats.mcnemar_exact(outcomes[a][:k, masks["test"]], wce[:k, masks["test"]])
            assert cells[4].startswith(f"WCE-only {t['b_only']}, {a}-only {t['a_only']}, ")
    with (out / "table1_per_block.csv").open() as f:
        per_block = list(csv.DictReader(f))
    assert len(per_block) == 18 * 5
    for r in per_block:  # each block's successes, as the outcomes have them
        a, b, seed = r["approach"], int(r["block"]), int(r["seed_index"])
        assert r["split"] == paper.block(b).split and r["name"] == paper.block(b).name
        assert int(r["successes"]) == int(outcomes[a][seed, ids == b].sum()), r

    assert ablate.main(args) == 0
    ab = report.load_outcomes(out / "ablation_outcomes.npz")
    assert set(ab) == set(ablate.VARIANTS) | {"_block_ids"}
    for v in ("DDPG-WCE", "CE"):  # the same approaches on the same placements as Table I
        np.testing.assert_array_equal(ab[v], outcomes[v])
    rows = _table_rows((out / "ablation.md").read_text())
    assert list(rows) == [report.ABLATION_LABELS.get(v, v) for v in ablate.VARIANTS]
    for v in ablate.VARIANTS:
        cells = rows[report.ABLATION_LABELS.get(v, v)]
        assert [c.split(" +- ")[0] + " +- " for c in cells] == [
            _rate_cell(ab[v], masks[s]) for s in ("train", "test")], (v, cells)
    # Figs. 4, 5: one bar group per block of the split (the figure is as wide as they need)
    for name, split in (("fig4_ablation_train.png", "train"), ("fig5_ablation_test.png", "test")):
        _assert_png_size(out / name, (max(6, 1.1 * len(paper.split_ids(split)) + 2), 3.6), 120)

    assert figures.main(["--run", str(finished_run), "--out", str(out)]) == 0
    info = json.loads((out / "figures.json").read_text())
    assert info["fig1"]["block"] == paper.test_ids[0]  # the set's first test block
    assert 0.0 <= info["fig1"]["q_min"] <= info["fig1"]["q_max"] <= 1.0
    assert info["fig1"]["q_min"] < info["fig1"]["q_max"]  # Q varies over the map
    assert info["fig2"] == pytest.approx(figures.fig2(tmp_path / "fig2_again.png"))
    assert info["fig2"]["wce_dist"] < info["fig2"]["ce_dist"]
    recs = [json.loads(x) for x in (finished_run / "metrics.jsonl").read_text().splitlines() if x]
    logged = {f"{r['phase']}/{k}" for r in recs for k in r}
    assert {"ddpg/critic_loss", "eval/wce_success", "sl/sl_loss"} <= set(info["curves"])
    assert set(info["curves"]) <= logged
    rows_of_panels = -(-len(info["curves"]) // 4)  # 4 panels a row
    _assert_png_size(out / "fig1_q_map.png", (11, 3.6), 120)
    _assert_png_size(out / "fig2_ce_vs_wce.png", (5, 5), 120)
    _assert_png_size(out / "training_curves.png", (16, 2.8 * rows_of_panels), 110)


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


def test_the_wide_row_is_asked_for_and_searches_otherwise(finished_run):
    """DDPG-WCE-wide is no default row, and `evaluate` accepts it; it searches with its own
    settings (its actions differ from DDPG-WCE's from the same actor on Table I's
    placements). Its outcomes are simulated as every search approach's."""
    env, nets, params, _ = evaluate.load(str(finished_run))
    assert evaluator.WIDE not in evaluate.table_approaches(nets)
    cfg = EvalConfig(episodes=1)
    ev = evaluator.Evaluator(env, nets, params, cfg)
    episodes = evaluator.make_episodes(env, cfg)
    wce, wide = (np.asarray(ev.actions(a, episodes)) for a in ("DDPG-WCE", evaluator.WIDE))
    assert wide.shape == wce.shape and np.abs(wide - wce).max() > 1e-3
    with pytest.raises(ConfigError, match="DDPG-WCE-widest"):
        evaluate.evaluate(env, nets, params, cfg, ("DDPG-WCE-widest",), progress=False)


def test_physics_flag_swaps_the_grasps_physics_and_says_so(finished_run, capsys):
    """--physics: the run's networks and scene, another EnvConfig.impl, named in the table's
    provenance; a physics the run's settings rule out is a one-line error before a compile."""
    env, _, params, dirs = evaluate.load(str(finished_run), physics="jax")
    trained = params["config"].env.impl
    assert trained != "jax" and env.config.impl == "jax"
    assert env.config == dataclasses.replace(params["config"].env, impl="jax")
    meta = report.meta_for(dirs, EvalConfig(), params, 0.0, env.config.impl)
    assert meta["physics"] == {"impl": "jax", "trained_with": trained}
    summary = {"splits": {"train": {"DDPG": {"seed_mean": 0.5, "ci95": 0.1}}}}
    assert f"Grasps simulated with impl jax (the run trained with {trained})" in \
        report.ablation_markdown(summary, meta)
    same = report.meta_for(dirs, EvalConfig(), params, 0.0, trained)
    assert "physics" not in same and "Grasps simulated" not in report.ablation_markdown(
        summary, same)
    with pytest.raises(SystemExit) as e:  # argparse: not an implementation
        evaluate.main(["--run", str(finished_run), "--physics", "cuda"])
    assert e.value.code == 2 and "--physics" in capsys.readouterr().err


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
        stats.summarise(r2, env.objects), meta)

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


def test_table1_of_a_set_without_the_catalogs_splits():
    """A set of novel objects alone (assets/validation.json) gets its own column only."""
    from wce_mjx import blocks

    objs = blocks.load(blocks.ASSET.parent / "validation.json")
    ids = np.repeat(np.array(objs.ids), 3)
    r = {"_block_ids": ids, "DDPG": np.ones((1, len(ids))),
         "DDPG-WCE": np.zeros((1, len(ids)))}
    md = report.table1_markdown(stats.summarise(r, objs), {"episodes": 100, "seeds": 1})
    assert "| Approach | Novel (ours) | Novel paired vs DDPG-WCE |" in md
    assert ("| DDPG | 100.00 +- 0.00% [100.0, 100.0] | "
            "WCE-only 0, DDPG-only 24, p = 1.19e-07 |") in md
    assert "Train (paper)" not in md


def test_progress_evaluations_simulate_in_eval_physics(monkeypatch):
    """TrainConfig.eval_physics: the progress evaluator of an MJX world simulates its grasps
    (and draws its placements) in the physics named; '' keeps the world's own."""
    from tests.conftest import tiny_cfg
    from wce_mjx.env import GraspEnv
    from wce_mjx.params import networks

    seen = []
    init = evaluator.Evaluator.__init__

    def record(self, env, *args, **kwargs):
        env.config.validate()  # MJX's contact limit is dropped for C MuJoCo
        seen.append(env.config.impl)
        init(self, env, *args, **kwargs)

    monkeypatch.setattr(evaluator.Evaluator, "__init__", record)
    base = tiny_cfg()
    mjx = dataclasses.replace(base, env=dataclasses.replace(base.env, impl="jax",
                                                            max_contact_points=16))
    for cfg, want in ((dataclasses.replace(mjx, eval_physics="native"), "native"),
                      (mjx, "jax"), (dataclasses.replace(mjx, eval_physics="jax"), "jax")):
        cfg.validate()
        evaluator.progress_evaluator(cfg, GraspEnv(cfg.env), networks(cfg))
        assert seen.pop() == want
    with pytest.raises(ConfigError, match="eval_physics"):
        dataclasses.replace(mjx, eval_physics="bullet").validate()
