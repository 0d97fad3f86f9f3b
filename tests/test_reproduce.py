"""`python -m wce_mjx.reproduce`: the whole pipeline on a CPU, stopped by its time limit and
continued by the same command; bad input rejected before anything compiles."""

import json
import shutil
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wce_mjx import report, reproduce, runs

# the conftest's tiny run (smoke preset shortened) as flags, so that the pipeline's programs
# are the ones other tests compile (a shared persistent compilation cache)
TINY = ["--preset", "smoke", "--seeds", "1", "--sl_seeds", "1", "--chunk", "16",
        "--checkpoint_every", "32", "--eval_every", "32", "--eval_episodes", "1",
        "--ddpg.iterations", "64", "--sl.iterations", "32", "--novel", "none",
        "--episodes", "1", "--grasp_chunk", "64"]
FILES = ["table1.md", "table1.json", "table1_per_block.csv", "table1_outcomes.npz",
         "ablation.md", "ablation.json", "ablation_outcomes.npz", "fig4_ablation_train.png",
         "fig5_ablation_test.png", "fig1_q_map.png", "fig2_ce_vs_wce.png",
         "training_curves.png", "figures.json", "metrics.jsonl", "config.json",
         "provenance.json", "reproduce.json"]
KEPT = ["config.json", "metrics.jsonl", "segments.jsonl", "summary.json", "trained_on.json",
        "export/ddpg", "export/sl"]


@pytest.fixture()
def folders(tmp_path, monkeypatch):
    monkeypatch.setattr(runs, "RUNS", tmp_path / "runs")
    monkeypatch.setattr(runs, "RESULTS", tmp_path / "results")
    return tmp_path / "runs" / "smoke", tmp_path / "results" / "smoke"


def _stages(out):
    return json.loads((out / "provenance.json").read_text())["stages"]


@pytest.fixture(scope="module")
def one_seed(tmp_path_factory):
    """TINY stopped by its time limit (0.06 s: training starts, then stops after its first
    chunk with a checkpoint), then finished by the same command: the folders as that left
    them, and what the stopped call had written. The pipeline tests start from a copy (one
    xdist group, so that it runs once: the shared tiny run's, whose programs it reuses)."""
    base = tmp_path_factory.mktemp("one_seed")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(runs, "RUNS", base / "runs")
        mp.setattr(runs, "RESULTS", base / "results")
        run_dir, out = base / "runs" / "smoke", base / "results" / "smoke"
        stopped = {"code": reproduce.main([*TINY, "--time-limit", "0.001"]),
                   "stages": _stages(out),
                   "metrics": (run_dir / "seed0" / "metrics.jsonl").read_text(),
                   "results": sorted(p.name for p in out.iterdir()),
                   "kept": (out / "seeds" / "seed0").exists()}
        finished = reproduce.main(TINY)
    return types.SimpleNamespace(run_dir=run_dir, out=out, stopped=stopped, finished=finished)


def _from(one_seed, folders):
    """The finished one-seed folders copied to this test's own (times of the files kept)."""
    run_dir, out = folders
    shutil.copytree(one_seed.run_dir, run_dir)
    shutil.copytree(one_seed.out, out)
    return run_dir, out


@pytest.mark.optimized
@pytest.mark.xdist_group("finished_run")
def test_pipeline_stops_at_its_time_limit_and_the_same_command_finishes(one_seed, folders,
                                                                        capsys):
    stopped, finished = one_seed.stopped, one_seed.finished
    assert stopped["code"] == reproduce.STOPPED
    st = stopped["stages"]
    assert st["ddpg"]["status"] == "stopped" and "table1" not in st
    assert json.loads(stopped["metrics"].splitlines()[-1])["iteration"] == 16
    assert "table1.json" not in stopped["results"] and not stopped["kept"]

    assert finished == 0
    run_dir, out = _from(one_seed, folders)
    for f in FILES:
        assert (out / f).exists(), f
    for f in KEPT:  # the seed is kept in the results folder, parameters included
        assert (out / "seeds" / "seed0" / f).exists(), f
    st = _stages(out)
    assert [c["status"] for c in st["ddpg"]["calls"]] == ["stopped", "done"]
    assert all(st[s]["status"] == "done" for s in reproduce.STAGE_NAMES)
    for s in reproduce.STAGE_NAMES:  # provenance of every stage
        assert {"card", "commit", "date", "wall_s"} <= set(st[s]), s
        for call in st[s]["calls"]:  # its compiles, as runs.CompileCounter counts them (a
            c = call["compiles"]  # stage may compile nothing: the process holds its programs)
            assert set(c) == {"count", "seconds", "cache_hits", "top"}, (s, c)
            assert (c["top"] == []) == (c["count"] == 0), (s, c)
            assert sum(t["count"] for t in c["top"]) <= c["count"] and len(c["top"]) <= 8, (s, c)
    # the first evaluation stage compiled its programs; the ablation after it found Table I's
    # DDPG-WCE and CE in the store and computed only its three other variants
    assert st["table1"]["calls"][-1]["compiles"]["count"] > 0
    assert st["ablation"]["chunks_computed"] == 3 * 2  # 3 variants x (search + grasps)
    # Fig. 1's q map jits a new function each time: the figures stage compiles (or loads) it
    assert st["figures"]["calls"][0]["compiles"]["count"] >= 1
    phases = json.loads((out / "seeds" / "seed0" / "summary.json").read_text())["phases"]
    assert phases["ddpg"]["iteration"] == 64 and phases["sl"]["iteration"] == 32
    trained_on = json.loads((out / "seeds" / "seed0" / "trained_on.json").read_text())
    assert set(trained_on) == {"ddpg", "sl"} and "card" in trained_on["ddpg"]
    assert st["table1"]["approaches"] == ["DDPG", "CE", "DDPG-CE", "DDPG-WCE"]  # before SL
    assert st["table1_sl"]["approaches"] == list(reproduce.evaluate.APPROACHES)
    assert st["table1_sl"]["evaluated_seeds"] == [0] and st["table1_sl"]["sl_seeds"] == [0]
    seg = [json.loads(x) for x in (out / "seeds" / "seed0" / "segments.jsonl").read_text()
           .splitlines()]
    assert [(r["start_iteration"], r["iteration"]) for r in seg if r["phase"] == "ddpg"] == [
        (0, 16), (16, 64)]

    table = json.loads((out / "table1.json").read_text())
    assert set(table["splits"]["train"]) == {"SL", "DDPG", "CE", "DDPG-CE", "DDPG-WCE"}
    assert set(table["splits"]) == {"train", "test"}  # --novel none: the catalog only
    t1 = report.load_outcomes(out / "table1_outcomes.npz")
    ab = report.load_outcomes(out / "ablation_outcomes.npz")
    assert t1["DDPG-WCE"].shape == (1, 18) and t1["SL"].shape == (1, 18)
    for v in ("DDPG-WCE", "CE"):  # the ablation's WCE and CE are Table I's episodes
        np.testing.assert_array_equal(ab[v], t1[v])
    assert set(ab) - {"_block_ids"} == set(reproduce.ablate.VARIANTS)
    for a in ("DDPG", "DDPG-WCE"):  # the table's rows are the saved episodes' means
        for split in ("train", "test"):
            mask = reproduce.stats.split_mask(t1["_block_ids"], split, reproduce.blocks.paper())
            assert table["splits"][split][a]["rate"] == pytest.approx(
                float(t1[a][:, mask].mean())), (a, split)

    # finished: the same command again does nothing
    calls = {s: len(v["calls"]) for s, v in _stages(out).items()}
    assert reproduce.main(TINY) == 0
    assert {s: len(v["calls"]) for s, v in _stages(out).items()} == calls

    # a results file lost: Table I is rebuilt from the stored chunks, to the same episodes
    (out / "table1.json").unlink()
    capsys.readouterr()
    assert reproduce.main(TINY) == 0
    log = capsys.readouterr().out
    assert "ddpg: done before" in log
    for s in ("table1", "table1_sl"):  # it, and the stages that read or rewrite its files
        assert f"{s}: starting" in log, s
    for s in ("ablation", "figures", "sl"):  # the stages that do not
        assert f"{s}: done before" in log, s
    assert "chunks computed" in log and " 0 chunks computed" in log
    assert " 1 chunks computed" not in log and " 2 chunks computed" not in log
    np.testing.assert_array_equal(report.load_outcomes(out / "table1_outcomes.npz")["SL"],
                                  t1["SL"])

    # another machine with the results folder alone: nothing trains again (the seed is
    # kept), every chunk is computed anew, and the outcomes are the same
    shutil.rmtree(run_dir)
    capsys.readouterr()
    assert reproduce.main(TINY) == 0
    log = capsys.readouterr().out
    assert "ddpg: seed 0" not in log and "sl: seed 0" not in log
    for a in ("SL", "DDPG", "CE", "DDPG-WCE"):
        np.testing.assert_array_equal(report.load_outcomes(out / "table1_outcomes.npz")[a],
                                      t1[a])
    assert not (run_dir / "seed0" / "checkpoints").exists()


@pytest.mark.optimized
@pytest.mark.xdist_group("finished_run")
def test_a_larger_seed_count_adds_seeds_and_evaluates_them_with_the_kept_ones(one_seed, folders):
    """--seeds 1, then --seeds 2: seed 0 is not trained again, seed 1 is trained in its own
    run, and Table I covers both; seed 0's rows are the episodes it had alone."""
    assert one_seed.finished == 0
    run_dir, out = _from(one_seed, folders)
    alone = report.load_outcomes(out / "table1_outcomes.npz")
    stamp = (out / "seeds" / "seed0" / "export").stat().st_mtime_ns
    two = [*TINY[:TINY.index("--seeds")], "--seeds", "2", *TINY[TINY.index("--seeds") + 2:]]
    assert reproduce.main(two) == 0
    both = report.load_outcomes(out / "table1_outcomes.npz")
    assert (out / "seeds" / "seed0" / "export").stat().st_mtime_ns == stamp  # not retrained
    assert (run_dir / "seed1" / "checkpoints" / "ddpg").exists()
    for a in ("DDPG", "CE", "DDPG-CE", "DDPG-WCE"):
        assert both[a].shape == (2, 18), a
        np.testing.assert_array_equal(both[a][0], alone[a][0])
    assert both["SL"].shape == (1, 18)  # --sl_seeds 1: SL is seed 0's alone
    st = _stages(out)
    assert st["table1_sl"]["evaluated_seeds"] == [0, 1] and st["table1_sl"]["sl_seeds"] == [0]
    assert st["ddpg"]["seed0"] == "kept before" and st["ddpg"]["seed1"]["iteration"] == 64
    assert st["sl"]["seed0"] == "kept before"
    seeds = {json.loads(x)["seed"] for x in (out / "metrics.jsonl").read_text().splitlines()}
    assert seeds == {0, 1}

    # then --sl_seeds 2: SL is trained for kept seed 1 alone; the stages before SL stand
    sl2 = [*two[:two.index("--sl_seeds")], "--sl_seeds", "2", *two[two.index("--sl_seeds") + 2:]]
    ddpg_stamp = (out / "seeds" / "seed1" / "export" / "ddpg").stat().st_mtime_ns
    assert reproduce.main(sl2) == 0
    more = report.load_outcomes(out / "table1_outcomes.npz")
    assert more["SL"].shape == (2, 18)
    np.testing.assert_array_equal(more["SL"][0], both["SL"][0])
    assert (out / "seeds" / "seed1" / "export" / "sl").exists()
    assert (out / "seeds" / "seed1" / "export" / "ddpg").stat().st_mtime_ns == ddpg_stamp
    st = _stages(out)
    assert st["sl"]["seed0"] == "kept before" and st["sl"]["seed1"]["iteration"] == 32
    assert st["table1_sl"]["sl_seeds"] == [0, 1] and len(st["table1"]["calls"]) == 2
    # fewer SL seeds than are kept would drop a trained seed's SL from Table I: refused
    with pytest.raises(SystemExit) as e:
        reproduce.main(two)
    assert e.value.code == 2


@pytest.mark.optimized
@pytest.mark.xdist_group("finished_run")
def test_a_row_beyond_the_paper_is_added_to_a_finished_folder_from_its_stored_chunks(
        one_seed, folders, capsys):
    """--beyond DDPG-WCE-wide on a finished folder: nothing trains, only the two Table I stages
    run again, with the wide row after the paper's, the paper's rows are the stored episodes (no
    chunk of theirs computed again), and the same command again does nothing."""
    assert one_seed.finished == 0
    run_dir, out = _from(one_seed, folders)
    before = report.load_outcomes(out / "table1_outcomes.npz")
    calls0 = {s: len(v["calls"]) for s, v in _stages(out).items()}
    wide = [*TINY, "--beyond", "DDPG-WCE-wide"]
    capsys.readouterr()
    assert reproduce.main(wide) == 0
    log = capsys.readouterr().out
    assert "ddpg: done before" in log and "ddpg: seed 0" not in log
    for stage in ("ablation", "figures", "sl"):  # they read nothing Table I's row changes
        assert f"{stage}: done before" in log, stage
    grew = {s for s, v in _stages(out).items() if len(v["calls"]) > calls0[s]}
    assert grew == {"table1", "table1_sl"}, grew
    for i, name in enumerate(("DDPG", "CE", "DDPG-CE", "DDPG-WCE"), 1):  # read back
        assert f"table1: {name} ({i}/5, 0 chunks computed" in log, name
    assert "table1: DDPG-WCE-wide (5/5, 2 chunks computed" in log  # its search and grasps
    assert "table1: DDPG-WCE-wide (6/6, 0 chunks computed" in log  # table1_sl: stored
    st = _stages(out)
    assert st["table1"]["approaches"] == ["DDPG", "CE", "DDPG-CE", "DDPG-WCE", "DDPG-WCE-wide"]
    assert st["table1_sl"]["approaches"][-1] == "DDPG-WCE-wide"
    after = report.load_outcomes(out / "table1_outcomes.npz")
    for a in ("SL", "DDPG", "CE", "DDPG-CE", "DDPG-WCE"):
        np.testing.assert_array_equal(after[a], before[a])
    assert after["DDPG-WCE-wide"].shape == (1, 18)
    table = json.loads((out / "table1.json").read_text())
    assert "DDPG-WCE-wide" in table["splits"]["test"]
    calls = {s: len(v["calls"]) for s, v in _stages(out).items()}
    assert reproduce.main(wide) == 0 and reproduce.main(TINY) == 0  # done, with or without it
    assert {s: len(v["calls"]) for s, v in _stages(out).items()} == calls


@pytest.mark.parametrize("argv,needle", [
    (["--time-limit", "0"], "--time-limit"),
    (["--beyond", "DDPG-WCE-LCB"], "--beyond"),
    (["--novel", "nothing.json"], "nothing.json"),
    (["--preset", "nope"], "preset"),
    (["--episodes", "0"], "episodes"),
    (["--search.elites", "99"], "search.elites"),
    (["--chunk", "333"], "chunk"),
    (["--blocks", "assets/blocks.json", "--env.objects", "assets/novel.json"],
     "different object sets"),  # one rule for --blocks and --env.objects, in every command
])
def test_bad_input_rejected_before_compile(capsys, folders, argv, needle):
    with pytest.raises(SystemExit) as e:
        reproduce.main(["--preset", "smoke", *argv])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) <= 2, err
    assert not folders[0].exists()  # nothing was made


def test_settings_must_match_the_run_folder_and_the_results(tmp_path, folders, capsys):
    run_dir, out = folders
    (run_dir / "seed0").mkdir(parents=True)
    plan = reproduce.make_plan(reproduce.command().parse(TINY))
    (run_dir / "seed0" / "config.json").write_text(json.dumps(
        reproduce.cli.to_dict(plan.seed_config(0)) | {"chunk": 32}))
    with pytest.raises(SystemExit):
        reproduce.main(TINY)
    err = capsys.readouterr().err
    assert "other settings" in err and "chunk (saved 32, given 16)" in err
    shutil.rmtree(run_dir)
    out.mkdir(parents=True)
    (out / "reproduce.json").write_text(json.dumps({"settings": {"eval": {"episodes": 7}}}))
    with pytest.raises(SystemExit):
        reproduce.main(TINY)
    assert "eval.episodes (saved 7, given 1)" in capsys.readouterr().err
    (out / "reproduce.json").unlink()
    run_dir.mkdir(parents=True)  # one run folder for all seeds: the layout before seed runs
    (run_dir / "config.json").write_text(json.dumps(reproduce.cli.to_dict(plan.train)))
    with pytest.raises(SystemExit):
        reproduce.main(TINY)
    assert "--run_name NEW" in capsys.readouterr().err


def test_seed_runs_are_the_experiments_seeds(folders):
    plan = reproduce.make_plan(reproduce.command().parse(
        [*TINY[:TINY.index("--seeds")], "--seeds", "3", "--seed", "4",
         *TINY[TINY.index("--seeds") + 2:]]))
    assert plan.seeds == [4, 5, 6] and plan.sl_seeds == [4]
    for s in plan.seeds:
        cfg = plan.seed_config(s)
        cfg.validate()
        assert (cfg.seed, cfg.seeds, cfg.train_sl) == (s, 1, s == 4)
        assert reproduce.params.experiment_diff(cfg, plan.train) == []
        # seed s of the experiment gets the key its own run gets
        np.testing.assert_array_equal(
            reproduce.train.seed_keys(cfg, "ddpg")[0],
            reproduce.train.seed_keys(plan.train, "ddpg")[s - 4])


def test_novel_set_must_hold_the_training_objects(tmp_path, folders, capsys):
    lone = tmp_path / "lone.json"
    lone.write_text(json.dumps({"blocks": [
        {"id": 1, "name": "Q1", "split": "train", "cells": [[0, 0, 0]], "grasps": [[0, 0, 0]]}]}))
    with pytest.raises(SystemExit):
        reproduce.main(["--preset", "smoke", "--novel", str(lone)])
    assert "lacks objects of the training set" in capsys.readouterr().err


def test_compile_counter_counts_the_programs_compiled_inside_it():
    """Provenance's `compiles` (runs.CompileCounter): one per program compiled (or read from
    the persistent cache) in the block, none for a program already compiled."""
    f = jax.jit(lambda x: x * 3 + 1)  # a new function: nothing of it compiled yet
    x3, x4 = jnp.ones(3), jnp.ones(4)  # (made outside: making them compiles programs too)
    with runs.CompileCounter() as c:
        f(x3)
        f(x3)  # the same program
        f(x4)  # another shape: a second program
    s = c.summary()
    assert s["count"] == 2 and [(t["fun"], t["count"]) for t in s["top"]] == [
        ("jit(<lambda>)", 2)]
    with runs.CompileCounter() as again:
        f(x3)
    assert again.summary()["count"] == 0 and again.summary()["top"] == []


def test_the_committed_paper_results_continue_and_keep_their_sl_seeds():
    """experiments/results/paper/ (saved before config fields added since, SL later grown to
    all 5 seeds) is continued by the paper command: no settings differ and every stage is
    done; fewer SL seeds than it keeps are refused, naming the seed left out."""
    plan = reproduce.make_plan(reproduce.command().parse(["--seeds", "5", "--sl_seeds", "5"]))
    assert plan.out == runs.RESULTS / "paper" and plan.sl_seeds == [0, 1, 2, 3, 4]
    rep = reproduce.Reproduction.__new__(reproduce.Reproduction)
    rep.plan = plan
    rep.prov = types.SimpleNamespace(data=json.loads((plan.out / "provenance.json").read_text()))
    assert all(rep.done(s) for s in reproduce.STAGES)
    with pytest.raises(reproduce.ConfigError, match="leaves seed 3 out"):
        reproduce.make_plan(reproduce.command().parse(["--seeds", "5", "--sl_seeds", "3"]))
