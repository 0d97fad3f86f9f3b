"""The training CLI: presets, resume equivalence, Ctrl-C/NaN handling, bad input."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wce_mjx import checkpoints, params, runs, train
from wce_mjx.config import ConfigError, DDPGConfig, TrainConfig

from .conftest import tiny_cfg

ROOT = Path(__file__).resolve().parents[1]


def _leaves(tree):
    return [np.asarray(x) for x in jax.tree_util.tree_leaves(tree)]


def test_run_folder_contents(finished_run):
    for name in ("config.json", "metrics.jsonl", "summary.json"):
        assert (finished_run / name).exists(), name
    assert checkpoints.latest_step(finished_run / "checkpoints" / "ddpg") == 64
    assert checkpoints.latest_step(finished_run / "checkpoints" / "sl") == 32
    recs = [json.loads(x) for x in (finished_run / "metrics.jsonl").read_text().splitlines()]
    ddpg_recs = [r for r in recs if r["phase"] == "ddpg"]
    assert [r["iteration"] for r in ddpg_recs] == [16, 32, 48, 64]
    for key in ("critic_loss", "actor_loss", "q_mean", "explore_reward", "eps", "sigma", "beta"):
        assert key in ddpg_recs[0]
    evals = [r for r in recs if r["phase"] == "eval"]
    assert [r["iteration"] for r in evals] == [32, 64]
    assert all(0 <= r["actor_success"] <= 1 and 0 <= r["wce_success"] <= 1 for r in evals)
    assert any((finished_run / "tb").rglob("events.out.tfevents.*"))
    cfg = runs.load_config(finished_run)
    assert cfg == tiny_cfg()


@pytest.mark.optimized
def test_resume_equals_uninterrupted(finished_run, tmp_path):
    run_dir = tmp_path / "stopped"
    # stop after 3 chunks (iteration 48) without saving, as a kill would: the newest
    # checkpoint is at 32, so the resumed run redoes chunk 3 and its log lines
    first = train.train(tiny_cfg(), run_dir, max_chunks=3)
    assert first.get("stopped")
    assert checkpoints.latest_step(run_dir / "checkpoints" / "ddpg") == 32
    train.train(runs.load_config(run_dir), run_dir)
    a, b = params.load(finished_run), params.load(run_dir)
    for k in ("actor", "critic", "sl"):
        for x, y in zip(_leaves(a[k]), _leaves(b[k]), strict=True):
            np.testing.assert_array_equal(x, y)
    iters = [json.loads(x)["iteration"] for x in (run_dir / "metrics.jsonl").read_text()
             .splitlines() if json.loads(x)["phase"] == "ddpg"]
    assert iters == [16, 32, 48, 64]  # no duplicated lines after the resume
    evals = [json.loads(x) for x in (run_dir / "metrics.jsonl").read_text().splitlines()
             if json.loads(x)["phase"] == "eval"]
    assert [r["iteration"] for r in evals] == [32, 64]
    ref = [json.loads(x) for x in (finished_run / "metrics.jsonl").read_text().splitlines()
           if json.loads(x)["phase"] == "eval"]
    assert [r["wce_success"] for r in evals] == [r["wce_success"] for r in ref]


@pytest.mark.optimized
def test_time_limit_stops_with_a_checkpoint_then_resume_finishes(finished_run, tmp_path):
    run_dir = tmp_path / "timed"
    summary = train.train(tiny_cfg(), run_dir, time_limit_s=0.0)
    assert summary.get("stopped")
    assert summary["phases"]["ddpg"]["iteration"] == 16  # the first chunk, then stopped
    assert checkpoints.latest_step(run_dir / "checkpoints" / "ddpg") == 16
    assert not (run_dir / "summary.json").exists()
    # a run stopped inside DDPG exports and loads without SL, and says how far it got
    params.export(run_dir)
    assert not (run_dir / "export" / "sl").exists()
    part = params.load(run_dir)
    assert "sl" not in part and part["trained"] == {"ddpg": [16, 64]}
    summary = train.train(tiny_cfg(), run_dir)
    assert not summary.get("stopped")
    # the wall-clock of both segments is kept: segments.jsonl chains 0 -> 16 -> 64 for DDPG
    seg = [json.loads(x) for x in (run_dir / "segments.jsonl").read_text().splitlines()]
    ddpg = [r for r in seg if r["phase"] == "ddpg"]
    assert [(r["start_iteration"], r["iteration"]) for r in ddpg] == [(0, 16), (16, 64)]
    assert ddpg[0]["init_s"] > 0 and ddpg[1]["init_s"] == 0.0
    total = summary["phases"]["ddpg"]["total_wall_s"]
    assert total == pytest.approx(sum(r["init_s"] + r["wall_s"] for r in ddpg))
    assert total > summary["phases"]["ddpg"]["wall_s"]
    # resuming a finished run adds no segment and keeps the totals
    again = train.train(tiny_cfg(), run_dir)
    assert (run_dir / "segments.jsonl").read_text().count("\n") == len(seg)
    assert again["phases"]["ddpg"]["total_wall_s"] == pytest.approx(total)
    a = params.load(run_dir)
    b = params.load(finished_run)
    assert a["trained"] == {"ddpg": [64, 64], "sl": [32, 32]}
    for x, y in zip(jax.tree_util.tree_leaves(a["actor"]), jax.tree_util.tree_leaves(b["actor"]),
                    strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_seed_keys_match_single_seed_runs():
    many = train.seed_keys(tiny_cfg(seed=3, seeds=3), "ddpg")
    for i in range(3):
        one = train.seed_keys(tiny_cfg(seed=3 + i, seeds=1), "ddpg")
        np.testing.assert_array_equal(np.asarray(many[i]), np.asarray(one[0]))


def test_nan_loss_stops_and_keeps_last_good_checkpoint(tmp_path):
    calls = {"n": 0}

    def init(keys):
        return {"w": jnp.zeros((keys.shape[0], 2))}

    def chunk(state):
        calls["n"] += 1
        loss = jnp.full((state["w"].shape[0], 1), np.nan if calls["n"] == 3 else 1.0)
        return {"w": state["w"] + 1}, {"critic_loss": loss}

    phase = train.Phase("ddpg", 64, init, chunk, ("critic_loss",))
    cfg = tiny_cfg()
    logger = runs.Logger(tmp_path)
    with pytest.raises(train.NaNLoss, match="critic_loss at iteration 48"):
        train.run_phase(phase, cfg, tmp_path, logger, train._Interrupt())
    ck = tmp_path / "checkpoints" / "ddpg"
    assert checkpoints.latest_step(ck) == 32
    _, state = checkpoints.restore(ck, jax.eval_shape(init, train.seed_keys(cfg, "ddpg")))
    np.testing.assert_array_equal(np.asarray(state["w"]), 2.0)


def test_a_resumed_phase_runs_the_program_the_first_run_compiled(tmp_path):
    # a restored state is committed to its device; the fresh one must be placed the same way,
    # or jit compiles a second program (with sharding annotations) on every resume
    chunk = jax.jit(lambda s: ({"w": s["w"] + 1}, {"critic_loss": s["w"][:, :1]}))
    phase = train.Phase("ddpg", 64, jax.jit(lambda k: {"w": jnp.zeros((k.shape[0], 2))}),
                        chunk, ("critic_loss",))
    cfg = tiny_cfg()
    run = lambda **kw: train.run_phase(phase, cfg, tmp_path, runs.Logger(tmp_path),  # noqa: E731
                                       train._Interrupt(), **kw)
    run(max_chunks=2)
    state, summary = run()
    assert summary["start_iteration"] == 32 and summary["iteration"] == 64
    np.testing.assert_array_equal(np.asarray(state["w"]), 4.0)
    assert chunk._cache_size() == 1


def _main_error(capsys, argv):
    with pytest.raises(SystemExit) as e:
        train.main(argv)
    assert e.value.code == 2
    return capsys.readouterr().err


@pytest.mark.parametrize("argv,needle", [
    (["--ddpg.batch_size", "2048"], "ddpg.batch_size"),
    (["--ddpg.actor_lr", "0"], "ddpg.actor_lr"),
    (["--ddpg.buffer_size", "-1"], "ddpg.buffer_size"),
    (["--ddpg.num_envs", "0"], "ddpg.num_envs"),
    (["--env.camera.image_size", "0"], "env.camera.image_size"),
    (["--seeds", "0"], "seeds"),
    (["--seeds", "4", "--seed_vmap", "3"], "seed_vmap"),
    (["--seeds", "2", "--sl_seeds", "3"], "sl_seeds"),
    (["--sl_seeds", "-1"], "sl_seeds"),
    (["--time-limit", "0"], "--time-limit"),
    (["--chunk", "333"], "chunk"),
    (["--preset", "nope"], "preset"),
    (["--ddpg.no_such_field", "1"], "ddpg.no_such_field"),
    (["--ddpg.iterations", "ten"], "ddpg.iterations"),
    (["--resume", "does-not-exist"], "does-not-exist"),
])
def test_bad_input_rejected_before_compile(capsys, argv, needle):
    err = _main_error(capsys, argv)
    assert needle in err, err
    # the error and a pointer to --help, not the ~60-line usage of every generated flag
    assert len(err.strip().splitlines()) <= 2 and "--help" in err, err


@pytest.mark.parametrize("argv,needle", [
    (["--net.critic", "crop"], "net.critic"),
    (["--net.actor", "big"], "net.actor"),
    (["--net.crop_px", "1"], "net.crop_px"),
    (["--net.crop_z", "1.5"], "net.crop_z"),
    (["--net.critic", "fmap", "--net.fmap_strides", "1,2"], "net.fmap_strides"),
    (["--eval_auc_grasps", "-1"], "eval_auc_grasps"),
])
def test_bad_network_flags_rejected_before_compile(capsys, argv, needle):
    err = _main_error(capsys, argv)
    assert needle in err, err


def test_resume_rejects_overrides_and_corrupt_checkpoints(finished_run, tmp_path, capsys):
    err = _main_error(capsys, ["--resume", str(finished_run), "--seeds", "2"])
    assert "--seeds" in err
    broken = tmp_path / "broken"
    import shutil

    shutil.copytree(finished_run, broken)
    (broken / "summary.json").unlink()
    for f in (broken / "checkpoints" / "ddpg" / "64").rglob("*"):
        if f.is_file() and f.stat().st_size > 1000:
            f.write_bytes(b"\0" * 16)
    rc = train.main(["--resume", str(broken)])
    assert rc == 1
    err = capsys.readouterr().err
    assert "corrupt" in err and "newest intact one is step 32" in err, err
    assert len(err.strip().splitlines()) <= 3, err  # not orbax's whole TensorStore spec


def test_help_lists_fields_with_defaults(capsys):
    with pytest.raises(SystemExit):
        train.main(["--help"])
    out = capsys.readouterr().out
    for flag in ("--ddpg.batch_size", "--env.camera.image_size", "--net.hidden", "--seeds",
                 "--resume", "--preset"):
        assert flag in out, flag
    assert "default 256" in out


@pytest.mark.slow
def test_kill_minus_9_then_resume_matches(finished_run, tmp_path):
    """A real `kill -9` of `python -m wce_mjx.train` mid-run, then --resume."""
    run_dir = tmp_path / "killed"
    cfg = tiny_cfg()
    args = [sys.executable, "-m", "wce_mjx.train", "--preset", "smoke", "--run_name", "x",
            "--chunk", "16", "--checkpoint_every", "32", "--ddpg.iterations", "64",
            "--sl.iterations", "32", "--eval_every", "32", "--eval_episodes", "1"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    # run in a copy of the runs folder: point RUNS at tmp via a path-style run name
    args[args.index("x")] = str(run_dir)
    proc = subprocess.Popen(args, cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    ck = run_dir / "checkpoints" / "ddpg"
    deadline = time.time() + 600
    while checkpoints.latest_step(ck) is None and time.time() < deadline:
        time.sleep(0.5)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert runs.load_config(run_dir) == dataclasses.replace(cfg, run_name=str(run_dir))
    rc = subprocess.run([*args[:3], "--resume", str(run_dir)], cwd=ROOT, env=env).returncode
    assert rc == 0
    a, b = params.load(finished_run), params.load(run_dir)
    for k in ("actor", "critic", "sl"):
        for x, y in zip(_leaves(a[k]), _leaves(b[k]), strict=True):
            np.testing.assert_array_equal(x, y)


def test_config_validation_messages():
    with pytest.raises(ConfigError, match="ddpg.prefill"):
        TrainConfig(ddpg=DDPGConfig(prefill=2000)).validate()


def test_export_then_load_without_checkpoints(finished_run, tmp_path):
    """--export keeps only the parameters; a run folder with just config + export evaluates."""
    import shutil

    assert train.main(["--export", str(finished_run)]) == 0
    assert train.main(["--export", str(finished_run)]) == 0  # again: nothing new, no error
    moved = tmp_path / "moved"
    moved.mkdir()
    shutil.copy(finished_run / "config.json", moved / "config.json")
    shutil.copytree(finished_run / runs.EXPORT, moved / runs.EXPORT)
    size = sum(f.stat().st_size for f in (moved / runs.EXPORT).rglob("*") if f.is_file())
    full = sum(f.stat().st_size for f in (finished_run / "checkpoints").rglob("*") if f.is_file())
    assert size < full / 2
    a, b = params.load(finished_run), params.load(moved)
    for k in ("actor", "critic", "sl"):
        for x, y in zip(_leaves(a[k]), _leaves(b[k]), strict=True):
            np.testing.assert_array_equal(x, y)


def test_logger_without_tensorboardx_still_writes_jsonl(tmp_path, monkeypatch, capsys):
    """A machine without tensorboardX (the GPU image lacks it) loses the TensorBoard files, not
    the run: the warning comes when the logger is made, before any compile."""
    monkeypatch.setitem(sys.modules, "tensorboardX", None)  # import raises ImportError
    log = runs.Logger(tmp_path)
    assert "tensorboardX is not installed" in capsys.readouterr().err
    log.log("ddpg", 16, [0, 1], {"critic_loss": np.array([0.5, 0.25])})
    log.close()
    recs = [json.loads(x) for x in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert [(r["seed"], r["critic_loss"]) for r in recs] == [(0, 0.5), (1, 0.25)]
    assert not (tmp_path / "tb").exists()


def test_runs_written_before_a_field_resume_with_what_they_were_trained_with(tmp_path):
    """A config.json without actor_objective (runs before it) keeps the logit objective it
    was trained with, one without net.critic / net.actor the paper's networks; the fields
    as written win."""
    cfg = tiny_cfg(ddpg=dataclasses.replace(tiny_cfg().ddpg, actor_objective="probability"))
    data = json.loads(json.dumps(dataclasses.asdict(cfg)))
    assert data["net"]["critic"] == "glimpse"
    (tmp_path / "config.json").write_text(json.dumps(data))
    loaded = runs.load_config(tmp_path)
    assert loaded.ddpg.actor_objective == "probability" and loaded.net.critic == "glimpse"
    del data["ddpg"]["actor_objective"], data["net"]["critic"], data["net"]["actor"]
    (tmp_path / "config.json").write_text(json.dumps(data))
    loaded = runs.load_config(tmp_path)
    assert loaded.ddpg.actor_objective == "logit" and loaded.net.critic == "paper"
    assert loaded.net.actor == "paper"
    assert tiny_cfg().ddpg.actor_shift_m > 0  # the default now: runs before it had none
    del data["ddpg"]["actor_shift_m"]
    (tmp_path / "config.json").write_text(json.dumps(data))
    assert runs.load_config(tmp_path).ddpg.actor_shift_m == 0.0
    # written with the shifts in whole pixels: the same shifts in metres at the run's camera
    del data["ddpg"]["critic_shift_m"]
    data["ddpg"] |= {"actor_shift_px": 6, "critic_shift_px": 2}
    (tmp_path / "config.json").write_text(json.dumps(data))
    px = cfg.env.camera.pixel_m
    loaded = runs.load_config(tmp_path).ddpg
    assert (loaded.actor_shift_m, loaded.critic_shift_m) == pytest.approx((6 * px, 2 * px))


def test_sl_seeds_trains_fewer_sl_seeds_with_the_first_keys(tmp_path):
    cfg = tiny_cfg(seeds=2, sl_seeds=1, sl=dataclasses.replace(tiny_cfg().sl, iterations=16))
    np.testing.assert_array_equal(np.asarray(train.seed_keys(cfg, "sl")),
                                  np.asarray(train.seed_keys(tiny_cfg(seeds=2), "sl"))[:1])
    assert train.seed_keys(cfg, "ddpg").shape == (2, 2)
    sl_phase = next(p for p in train.build(cfg)[2] if p.name == "sl")  # SL alone: cheaper
    state, summary = train.run_phase(sl_phase, cfg, tmp_path, runs.Logger(tmp_path),
                                     train._Interrupt())
    assert summary["iteration"] == 16
    assert {x.shape[0] for x in jax.tree_util.tree_leaves(state.params)} == {1}
    logged = [json.loads(x) for x in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert {r["seed"] for r in logged} == {0}


def test_progress_line_when_output_is_not_a_terminal():
    line = train.progress_line("ddpg", 3000, 50_000, 15.0, 3000,
                               {"critic_loss": np.array([0.1, 0.3]),
                                "explore_reward": np.array([0.5, 0.7])}, ("critic_loss",))
    assert line.startswith("[ddpg] 3000/50000 (6%) 5.00 ms/it, ETA 3m55s;"), line
    assert "critic_loss 0.2" in line and "explore_reward 0.6" in line


def test_runs_that_differ_only_in_name_or_seed_share_their_programs():
    """train.build caches the phases per program_config: another seed's run, a renamed run
    or one that saves at other iterations reuses the compiled init and chunk; a setting that
    changes a program does not. (Nothing is compiled here.)"""
    a = tiny_cfg()
    _, _, pa = train.build(a)
    b = dataclasses.replace(a, seed=3, run_name="other/seed3", preset="cpu",
                            checkpoint_every=2 * a.checkpoint_every)
    _, _, pb = train.build(b)
    assert [p.name for p in pa] == ["ddpg", "sl"]
    assert all(x.init is y.init and x.chunk is y.chunk for x, y in zip(pa, pb, strict=True))
    ddpg_only = train.build(dataclasses.replace(a, train_sl=False))[2]
    assert len(ddpg_only) == 1 and ddpg_only[0].chunk is pa[0].chunk
    other_sl = train.build(dataclasses.replace(a, sl=dataclasses.replace(a.sl, lr=a.sl.lr / 2)))[2]
    assert other_sl[0].chunk is pa[0].chunk and other_sl[1].chunk is not pa[1].chunk
    longer = train.build(dataclasses.replace(a, chunk=2 * a.chunk, checkpoint_every=64))[2]
    assert longer[0].chunk is not pa[0].chunk
    assert train.program_config(b) == train.program_config(a) != a
