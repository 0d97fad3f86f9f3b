"""wce_mjx.lab.compare on small fabricated evaluations (no training, no simulation)."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from wce_mjx import blocks, cli, report, stats
from wce_mjx.config import EnvConfig, EvalConfig, TrainConfig
from wce_mjx.lab import compare

ROOT = Path(__file__).resolve().parents[1]
EPISODES = 4  # per block
PAPER = blocks.paper()
IDS = np.repeat(PAPER.ids, EPISODES)
TEST = stats.split_mask(IDS, "test", PAPER)


def rewards(seeds: int = 2, seed: int = 0, **fixed: np.ndarray) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    r = {a: rng.integers(0, 2, (seeds, len(IDS))).astype(float) for a in ("DDPG", "DDPG-WCE")}
    r.update(fixed)
    return {**r, "_block_ids": IDS}


def metrics_lines(seeds: int, iterations: int, chunk: int, ms: float,
                  resume_at: int | None = None, compile_s: float = 5.0,
                  evals: dict[int, list[float]] | None = None, eval_s: float = 0.0) -> list[dict]:
    """ddpg lines with wall_s as train.run_phase writes it (restarting at a resume; a progress
    evaluation, eval_s seconds, counted in the next chunk), and eval lines {iteration:
    [wce_success per seed]}."""
    lines, t = [], 0.0
    for it in range(chunk, iterations + 1, chunk):
        first = it == chunk or (resume_at is not None and it == resume_at + chunk)
        if resume_at is not None and it == resume_at + chunk:
            t = 0.0
        t += (compile_s if first else 0.0) + ms * chunk / 1000
        t += eval_s if evals and it - chunk in evals and not first else 0.0
        lines += [{"phase": "ddpg", "iteration": it, "seed": s, "critic_loss": 0.1, "wall_s": t}
                  for s in range(seeds)]
        if evals and it in evals:
            lines += [{"phase": "eval", "iteration": it, "seed": s, "actor_success": v / 2,
                       "wce_success": v} for s, v in enumerate(evals[it])]
    return lines


def make_run(path: Path, r: dict[str, np.ndarray], lines: list[dict] | None = None,
             mode: str = "off", **eval_kw) -> Path:
    """A results folder as wce_mjx.evaluate leaves it, the run's metrics.jsonl and config.json
    beside it."""
    cfg = EvalConfig(**{"episodes": EPISODES, **eval_kw})
    seeds = next(v for k, v in r.items() if not k.startswith("_")).shape[0]
    meta = {"run": path.name, "episodes": cfg.episodes, "seeds": seeds, "trained": {},
            "eval_config": cli.to_dict(cfg)}
    summary = stats.summarise(r, PAPER)
    report.write_results(path, "table1", summary, meta, "", r)
    lines = lines if lines is not None else metrics_lines(seeds, 40, 10, 2.0)
    (path / "metrics.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))
    tcfg = cli.to_dict(TrainConfig())
    tcfg["ddpg"]["search_in_training"] = mode
    (path / "config.json").write_text(json.dumps(tcfg))
    return path


def test_outcomes_round_trip(tmp_path):
    r = rewards(seeds=3)
    report.save_outcomes(tmp_path / "o.npz", r)
    back = report.load_outcomes(tmp_path / "o.npz")
    assert set(back) == set(r)
    assert back["DDPG"].dtype == np.uint8 and back["_block_ids"].dtype == np.int32
    for k in r:
        np.testing.assert_array_equal(back[k], r[k])
    report.save_outcomes(tmp_path / "f.npz", {"x": np.array([[0.5, 1.0]]), "_block_ids": IDS[:2]})
    assert report.load_outcomes(tmp_path / "f.npz")["x"][0, 0] == 0.5  # not 0/1: kept as float


def test_identical_runs_pair_to_zero(tmp_path):
    r = rewards()
    a, b = make_run(tmp_path / "a", r), make_run(tmp_path / "b", r, mode="explore")
    assert compare.main([f"off={a}", f"explore={b}", "--out", str(tmp_path / "out")]) == 0
    m = json.loads((tmp_path / "out" / "modes.json").read_text())
    t = m["paired"]["test"]["explore"]["DDPG-WCE"]
    assert (t["run_only"], t["ref_only"], t["p_value"], t["diff"]) == (0, 0, 1.0, 0.0)
    assert t["diff_ci95"] == [0.0, 0.0]
    assert "DDPG-WCE" not in m["paired"]["test"]["off"]  # the reference against itself
    # the reference's own DDPG against its WCE agrees with evaluate's table
    s = stats.summarise(r, PAPER)["splits"]["test"]["DDPG"]["paired_vs_DDPG-WCE"]
    d = m["paired"]["test"]["off"]["DDPG"]
    assert (d["run_only"], d["ref_only"], d["p_value"]) == (s["a_only"], s["b_only"], s["p_value"])
    assert m["runs"]["explore"]["search_in_training"] == "explore"
    assert m["runs"]["off"]["splits"]["test"]["DDPG"]["seed_mean"] == pytest.approx(
        r["DDPG"][:, TEST].mean())
    assert "| explore | explore | DDPG-WCE |" in (tmp_path / "out" / "modes.md").read_text()


def test_run_succeeding_where_reference_fails(tmp_path):
    seeds = 2
    ref_wce = rewards(seeds)["DDPG-WCE"]
    ref_wce[:, TEST] = 0.0
    ref_wce[:, np.flatnonzero(TEST)[:5]] = 1.0  # the reference succeeds on 5 test episodes/seed
    better = np.ones_like(ref_wce)
    a = make_run(tmp_path / "a", rewards(seeds, **{"DDPG-WCE": ref_wce}))
    b = make_run(tmp_path / "b", rewards(seeds, seed=1, **{"DDPG-WCE": better}))
    runs = [compare.load_run("off", a), compare.load_run("both", b)]
    compare.check_pairable(runs)
    t = compare.modes(runs)["paired"]["test"]["both"]["DDPG-WCE"]
    n = seeds * int(TEST.sum())
    k = n - seeds * 5  # episodes where only the run succeeds
    assert (t["run_only"], t["ref_only"], t["discordant"], t["episodes"]) == (k, 0, k, n)
    assert t["p_value"] == pytest.approx(2 / 2**k)
    assert t["diff"] == pytest.approx(k / n)
    d = np.r_[np.ones(k), np.zeros(n - k)]
    half = 1.96 * d.std(ddof=1) / np.sqrt(n)
    assert t["diff_ci95"] == pytest.approx([k / n - half, k / n + half])
    assert t["diff_seed_min"] == t["diff_seed_max"] == pytest.approx(k / n)


def test_same_approach_pairing(tmp_path):
    """paired_same pairs a run's DDPG with the reference's DDPG, not with its DDPG-WCE."""
    ref = rewards(1)
    ref["DDPG"][:] = 0.0
    ref["DDPG-WCE"][:] = 1.0
    run = rewards(1, seed=1)
    run["DDPG"][:] = 0.0
    run["DDPG"][:, np.flatnonzero(~TEST)[:3]] = 1.0  # the run's actor: 3 training episodes
    a, b = make_run(tmp_path / "a", ref), make_run(tmp_path / "b", run)
    assert compare.main([f"default={a}", f"arm={b}", "--out", str(tmp_path / "out")]) == 0
    m = json.loads((tmp_path / "out" / "modes.json").read_text())
    same = m["paired_same"]["train"]["arm"]["DDPG"]
    assert (same["run_only"], same["ref_only"]) == (3, 0)
    assert same["diff"] == pytest.approx(3 / int((~TEST).sum()))
    against_wce = m["paired"]["train"]["arm"]["DDPG"]
    assert against_wce["ref_only"] == int((~TEST).sum()) - 3
    assert "default" not in m["paired_same"]["train"]  # the reference against itself
    assert "same approach, training blocks" in (tmp_path / "out" / "modes.md").read_text()


@pytest.mark.parametrize("what", ["episodes", "placement_seed", "seeds", "block_ids", "env"])
def test_unpairable_runs_are_rejected(tmp_path, capsys, what):
    a = make_run(tmp_path / "a", rewards())
    if what == "episodes":
        b = make_run(tmp_path / "b", rewards(), episodes=5)
    elif what == "placement_seed":
        b = make_run(tmp_path / "b", rewards(), placement_seed=1)
    elif what == "seeds":
        b = make_run(tmp_path / "b", rewards(seeds=3))
    elif what == "block_ids":
        r = rewards()
        b = make_run(tmp_path / "b", {**r, "_block_ids": IDS[::-1].copy()})
    else:
        b = make_run(tmp_path / "b", rewards())
        cfg = json.loads((b / "config.json").read_text())
        cfg["env"]["camera"]["image_size"] = 32
        (b / "config.json").write_text(json.dumps(cfg))
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as e:
        compare.main([f"off={a}", f"x={b}", "--out", str(out)])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert {"episodes": "episodes", "placement_seed": "placement_seed", "seeds": "seeds pair",
            "block_ids": "block ids", "env": "env"}[what] in err
    assert not out.exists()  # nothing written


def test_a_config_written_before_an_env_field_pairs_at_its_default(tmp_path):
    """A run whose config.json predates env.objects was trained on the catalog, as one
    with objects "" is: they pair; a different object set does not."""
    a = make_run(tmp_path / "a", rewards())
    b = make_run(tmp_path / "b", rewards())
    cfg = json.loads((b / "config.json").read_text())
    del cfg["env"]["objects"]
    (b / "config.json").write_text(json.dumps(cfg))
    assert compare.main([f"off={a}", f"old={b}", "--out", str(tmp_path / "out")]) == 0
    cfg["env"]["objects"] = "assets/novel.json"
    (b / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(SystemExit):
        compare.main([f"off={a}", f"old={b}", "--out", str(tmp_path / "out2")])


def test_a_run_trained_on_another_set_pairs_where_evaluated_on_the_catalog(tmp_path):
    """A run trained on assets/polycubes.json (issue 37's preset) and evaluated with --blocks
    assets/blocks.json: the table's meta names the set evaluated on, so the run pairs with
    the catalog's runs; a meta without it (evaluated on its own set) does not."""
    params = {"config": TrainConfig(env=EnvConfig(objects="assets/polycubes.json")),
              "seeds": [0]}
    meta = report.meta_for(tmp_path, EvalConfig(), params, 0.0, objects="assets/blocks.json")
    assert meta["objects"] == {"set": "assets/blocks.json",
                               "trained_with": "assets/polycubes.json"}
    assert "objects" not in report.meta_for(tmp_path, EvalConfig(), params, 0.0,
                                            objects="assets/polycubes.json")
    assert "Objects: assets/blocks.json" in report.table1_markdown(
        stats.summarise(rewards(), PAPER), meta)
    a = make_run(tmp_path / "a", rewards())
    b = make_run(tmp_path / "b", rewards())
    cfg = json.loads((b / "config.json").read_text())
    cfg["env"]["objects"] = "assets/polycubes.json"
    (b / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(SystemExit):
        compare.main([f"off={a}", f"poly={b}", "--out", str(tmp_path / "out")])
    table = json.loads((b / "table1.json").read_text())
    table["meta"]["objects"] = meta["objects"]
    (b / "table1.json").write_text(json.dumps(table))
    assert compare.main([f"off={a}", f"poly={b}", "--out", str(tmp_path / "out2")]) == 0


def test_curves_one_row_per_mode_and_iteration(tmp_path):
    r = rewards()
    la = metrics_lines(2, 40, 10, 2.0, evals={20: [0.2, 0.4], 40: [0.6, 1.0]})
    lb = metrics_lines(2, 30, 10, 2.0, evals={10: [0.1, 0.3], 20: [0.5, 0.5], 30: [0.9, 0.7]})
    a, b = make_run(tmp_path / "a", r, la), make_run(tmp_path / "b", r, lb)
    out = tmp_path / "out"
    assert compare.main([f"off={a}", f"distill={b}", "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "curves.csv").open()))
    assert [(x["mode"], int(x["iteration"])) for x in rows] == [
        ("off", 20), ("off", 40), ("distill", 10), ("distill", 20), ("distill", 30)]
    last = rows[1]
    assert float(last["wce_success_mean"]) == pytest.approx(0.8)
    assert (float(last["wce_success_min"]), float(last["wce_success_max"])) == (0.6, 1.0)
    assert float(last["actor_success_mean"]) == pytest.approx(0.4)
    assert (out / "curves.png").stat().st_size > 1000


def test_timing_sums_resumed_segments(tmp_path):
    r = rewards()
    # reference: 2 ms/it, 100 iterations in chunks of 10, no resume; run: 6 ms/it, one resume,
    # progress evaluations of 1.5 s at 30 and 70 (landing in the chunks at 40 and 80)
    a = make_run(tmp_path / "a", r, metrics_lines(2, 100, 10, 2.0, compile_s=5.0))
    ev = {30: [0.5, 0.5], 70: [0.5, 0.5]}
    b = make_run(tmp_path / "b", r, metrics_lines(2, 100, 10, 6.0, resume_at=50, compile_s=5.0,
                                                  evals=ev, eval_s=1.5))
    out = tmp_path / "out"
    assert compare.main([f"off={a}", f"explore={b}", "--out", str(out)]) == 0
    t = json.loads((out / "timing.json").read_text())["runs"]
    assert t["off"]["segments"] == 1 and t["explore"]["segments"] == 2
    assert t["off"]["wall_s"] == pytest.approx(5 + 0.2)
    assert t["explore"]["wall_s"] == pytest.approx(2 * 5 + 0.6 + 2 * 1.5)
    assert t["explore"]["eval_s"] == pytest.approx(3.0)
    assert t["off"]["eval_s"] == 0.0
    assert t["off"]["ms_per_iteration"] == pytest.approx(1000 * 5.2 / 100)
    assert t["off"]["steady_ms_per_iteration"] == pytest.approx(2.0)
    assert t["explore"]["steady_ms_per_iteration"] == pytest.approx(6.0)
    assert t["explore"]["steady_ms_per_iteration_ratio"] == pytest.approx(3.0)
    assert t["explore"]["ms_per_iteration_ratio"] == pytest.approx(13.6 / 5.2)
    assert "| explore |" in (out / "timing.md").read_text()


def test_sweep_choice_uses_final_progress(tmp_path):
    paths = {}
    for w, ev in {"0.1": {10: [0.9], 20: [0.3]}, "1": {10: [0.1], 20: [0.6]},
                  "10": {10: [0.5], 20: [0.6]}}.items():
        p = tmp_path / f"{w}.jsonl"
        p.write_text("".join(json.dumps(x) + "\n" for x in metrics_lines(1, 20, 10, 1.0,
                                                                          evals=ev)))
        paths[w] = p
    c = compare.sweep_choice(paths)
    assert c["distill_weight"] == 1.0  # best final value; the tie with 10 goes to the first
    assert c["candidates"]["0.1"] == {"iteration": 20, "actor_success": 0.15,
                                      "wce_success": 0.3}


def test_command_line_report(tmp_path):
    """`python -m wce_mjx.lab.compare LABEL=DIR ... --reference off --out RES`, as a user runs
    it: the reference comes first whatever the order given, and every output is written."""
    res = tmp_path / "res"
    make_run(res / "off", rewards())
    make_run(res / "explore", rewards(seed=3), mode="explore")
    p = subprocess.run([sys.executable, "-m", "wce_mjx.lab.compare", f"explore={res / 'explore'}",
                        f"off={res / 'off'}", "--reference", "off", "--out", str(res)],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    m = json.loads((res / "modes.json").read_text())
    assert list(m["runs"]) == ["off", "explore"]
    for f in ("modes.md", "curves.csv", "curves.png", "timing.md", "timing.json"):
        assert (res / f).stat().st_size > 0, f
