"""wce_mjx.lab.reach: success by the block's distance from the workspace centre."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wce_mjx import blocks, cli, evaluate, evaluator, report, stats
from wce_mjx.config import EvalConfig
from wce_mjx.env import GraspEnv
from wce_mjx.lab import reach
from wce_mjx.networks import make_networks

from .conftest import tiny_cfg


def test_block_distance_is_the_larger_coordinate():
    xy = np.array([[0.0, 0.0], [0.1, -0.02], [-0.03, -0.14], [0.05, 0.05]])
    np.testing.assert_allclose(reach.block_distance(xy), [0.0, 0.1, 0.14, 0.05])
    with pytest.raises(reach.ReachError, match="shape"):
        reach.block_distance(np.zeros((3, 3)))


def test_bin_rates_counts_each_episode_once():
    dist = np.array([0.0, 0.02, 0.03, 0.05, 0.06, 0.15, 0.2])  # 0.2: beyond the last edge
    out = np.array([[1, 1, 0, 0, 1, 1, 1], [1, 0, 0, 0, 0, 1, 1]])  # 2 seeds, pooled
    mask = np.array([True] * 6 + [True])
    r = reach.bin_rates(dist, out, mask, (0.0, 0.03, 0.06, 0.15))
    assert r["all"]["episodes"] == 14 and r["all"]["successes"] == 8
    got = [(b["episodes"], b["successes"]) for b in r["bins"]]
    # [0, 3) cm: episodes 0, 1; [3, 6): 2, 3; [6, 15] (upper edge included): 4, 5
    assert got == [(4, 3), (4, 0), (4, 3)]
    assert r["bins"][0]["rate"] == 0.75
    lo, hi = r["bins"][1]["wilson95"]
    assert lo == 0.0 and 0.4 < hi < 0.5  # Wilson at 0 of 4: [0, 0.49]
    masked = reach.bin_rates(dist, out, np.array([True, False, True, False, True, True, False]),
                             (0.0, 0.03, 0.06, 0.15))
    assert [b["episodes"] for b in masked["bins"]] == [2, 2, 4]


@pytest.mark.parametrize("edges", [(0.0,), (0.01, 0.05), (0.0, 0.05, 0.05), (0.0, 0.06, 0.03)])
def test_bad_edges(edges):
    with pytest.raises(reach.ReachError, match="edges"):
        reach.check_edges(edges)


def test_wilson_matches_known_values():
    lo, hi = reach.wilson(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-4) and hi == pytest.approx(0.7634, abs=1e-4)
    assert all(np.isnan(reach.wilson(0, 0)))


def _fake_evaluation(path, cfg, block_ids, seed=0):
    rng = np.random.default_rng(seed)
    r = {a: rng.integers(0, 2, (1, len(block_ids))).astype(float) for a in ("DDPG", "CE")}
    r["_block_ids"] = block_ids
    meta = {"run": path.name, "episodes": 1, "seeds": 1, "trained": {}, "card": "fabricated",
            "eval_config": cli.to_dict(EvalConfig(episodes=1))}
    report.write_results(path, "table1", stats.summarise(r, blocks.paper()), meta, "", r)
    (path / "config.json").write_text(json.dumps(cli.to_dict(cfg)))
    return r


def test_report_from_outcomes_bins_the_rebuilt_placements(tmp_path):
    cfg = tiny_cfg()
    env = GraspEnv(cfg.env)
    ep = evaluator.make_episodes(env, EvalConfig(episodes=1))
    res = tmp_path / "res"
    r = _fake_evaluation(res, cfg, ep.block_ids)
    out = tmp_path / "out"
    assert reach.main(["--results", str(res), "--out", str(out), "--edges", "0,5,10,15"]) == 0
    rep = json.loads((out / "reach.json").read_text())
    assert set(rep["rows"]) == {"DDPG", "CE"}
    d = np.max(np.abs(np.asarray(ep.states.pose)[:, :2]), axis=1)
    test = stats.split_mask(ep.block_ids, "test", env.objects)
    for a in ("DDPG", "CE"):
        bins = rep["rows"][a]["test"]["bins"]
        for b, (lo, hi) in zip(bins, [(0, 0.05), (0.05, 0.1), (0.1, 0.15)], strict=True):
            m = test & (d >= lo) & ((d < hi) if hi < 0.15 else (d <= hi))
            assert b["episodes"] == int(m.sum())
            assert b["successes"] == int(r[a][0, m].sum())
    train_bins = rep["rows"]["CE"]["train"]["bins"]
    assert sum(b["episodes"] for b in train_bins) == len(env.objects.train_ids)
    assert rep["meta"]["ce_init_sigma_m"] == pytest.approx(0.3 * 0.15)
    assert (out / "reach.png").stat().st_size > 0 and "## test blocks" in (
        out / "reach.md").read_text()


def test_other_placements_are_refused(tmp_path, capsys):
    cfg = tiny_cfg()
    res = tmp_path / "res"
    ids = np.repeat(blocks.paper().ids, 2)  # 2 per block: not EvalConfig's 1
    _fake_evaluation(res, cfg, ids.astype(np.int32))
    with pytest.raises(SystemExit):
        reach.main(["--results", str(res), "--out", str(tmp_path / "out")])
    assert "block ids" in capsys.readouterr().err


@pytest.mark.parametrize("argv,needle", [
    (["--edges", "0,6,3"], "--edges"), (["--edges", "0,a"], "--edges"),
    (["--wide-var", "0"], "--wide-var"), (["--argmax-k", "0"], "--argmax-k")])
def test_bad_input(argv, needle, tmp_path, capsys):
    with pytest.raises(SystemExit):
        reach.main(["--results", str(tmp_path), "--out", str(tmp_path / "o"), *argv])
    assert needle in capsys.readouterr().err


def test_best_of_uniform_is_the_critic_argmax():
    cfg = tiny_cfg()
    env = GraspEnv(cfg.env)
    nets = make_networks(cfg.net, (32, 32, 4), 3, "probability", cfg.env)
    _, critic = nets.init(jax.random.PRNGKey(3))
    ep = evaluator.make_episodes(env, EvalConfig(episodes=1), (1, 5, 9))
    key = jax.random.PRNGKey(11)
    best = reach.best_of_uniform(nets, critic, ep.obs, key, (4, 16), chunk=2)
    acts = reach.uniform_actions(key, 3, 16)
    for i in range(3):
        q = nets.critic(critic, jnp.broadcast_to(ep.obs[i], (16, *ep.obs.shape[1:])), acts[i])
        for k in (4, 16):
            np.testing.assert_array_equal(best[k][i], acts[i, int(jnp.argmax(q[:k]))])
    # the smaller set is a prefix of the larger, and other keys give other actions
    np.testing.assert_array_equal(reach.uniform_actions(key, 3, 4), acts[:, :4])
    assert not np.allclose(reach.uniform_actions(jax.random.PRNGKey(12), 3, 4), acts[:, :4])


def test_rows_of_a_run_on_its_own_evaluation(finished_run, tmp_path):
    """With --run, the paper's CE recomputed here repeats the evaluation's CE episode for
    episode (same machine, same placements and noise), and the new rows cover every episode."""
    res = tmp_path / "res"
    assert evaluate.main(["--run", str(finished_run), "--episodes", "1", "--approaches",
                          "DDPG,CE", "--out", str(res)]) == 0
    (res / "config.json").write_text((finished_run / "config.json").read_text())
    out = tmp_path / "out"
    assert reach.main(["--results", str(res), "--run", str(finished_run), "--out", str(out),
                       "--wide-var", "1", "--argmax-k", "4"]) == 0
    rep = json.loads((out / "reach.json").read_text())
    agree = rep["meta"]["ce_recomputed_agreement"]
    n = len(blocks.paper().ids)  # one episode per block
    assert agree == {"same": n, "episodes": n}
    new = ["CE (recomputed)", "CE, workspace-wide init (sigma^2 = 1)",
           "critic's best of 4 uniform"]
    assert list(rep["rows"]) == ["DDPG", "CE", *new]
    saved = np.load(out / "reach_outcomes.npz")
    assert sorted(saved.files) == sorted([*new, "_block_ids"])
    assert all(saved[k].shape == (1, n) for k in new)
