"""`python -m wce_mjx.lab.diagnose`: actor saturation, critic levels, random-grasp chance."""

import json

import jax
import jax.numpy as jnp
import pytest

from wce_mjx import blocks, evaluate, evaluator
from wce_mjx.config import EvalConfig
from wce_mjx.lab import diagnose


def test_report_of_a_run(finished_run, tmp_path):
    out = tmp_path / "diag"
    assert diagnose.main(["--run", str(finished_run), "--out", str(out), "--episodes", "1",
                          "--samples", "8", "--random-grasps", "2", "--critic-auc", "16"]) == 0
    rep = json.loads((out / "diagnose.json").read_text())
    (seed,) = rep["seeds"]
    assert 0.0 <= seed["actor_saturated"] <= 1.0
    assert len(seed["actor_mean_action"]) == 3
    assert 0.0 <= seed["q_uniform_mean"] <= seed["q_uniform_max"] <= 1.0
    assert rep["meta"]["states"] == len(blocks.paper().train_ids)  # the run's set: the paper's
    assert set(rep["random_grasps"]) == {str(i) for i in blocks.paper().ids}
    assert all(v in (0.0, 0.5, 1.0) for v in rep["random_grasps"].values())  # 2 grasps each
    (cr,) = rep["critic_ranking"]
    assert 0.0 <= cr["q_mean"] <= 1.0 and 0 <= cr["successes"] <= 16
    assert cr["log_loss"] > 0 and cr["base_rate_log_loss"] >= 0
    # the AUC is undefined (nan) if the 16 grasps hold no success or only successes
    assert (0.0 <= cr["auc"] <= 1.0) or (cr["successes"] in (0, 16) and cr["auc"] != cr["auc"])
    text = (out / "diagnose.md").read_text()
    assert "| 0 |" in text and "ROC AUC" in text


def test_saturated_actor_and_distances(finished_run):
    """A scaled-up actor is reported saturated in every state; the distances are those of
    the actions themselves."""
    env, nets, params, _ = evaluate.load(str(finished_run))
    ep = evaluator.make_episodes(env, EvalConfig(episodes=1), env.objects.train_ids)
    pick = lambda t: jax.tree_util.tree_map(lambda x: 1e4 * x[0], t)  # noqa: E731
    r = diagnose.networks_report(nets, pick(params["actor"]),
                                 jax.tree_util.tree_map(lambda x: x[0], params["critic"]),
                                 ep.obs, ep.states.pose[:, :2], env.config.workspace_half,
                                 jax.random.PRNGKey(0), 8)
    assert float(r["actor_saturated"]) == 1.0
    a = nets.actor(pick(params["actor"]), ep.obs)
    want = jnp.median(jnp.linalg.norm(a[:, :2] * env.config.workspace_half
                                      - ep.states.pose[:, :2], axis=-1))
    assert float(r["actor_dist_to_com_m"]) == pytest.approx(float(want), rel=1e-5)


@pytest.mark.parametrize("argv,needle", [(["--samples", "0"], "--samples"),
                                         (["--random-grasps", "-1"], "--random-grasps"),
                                         (["--critic-auc", "-1"], "--critic-auc")])
def test_bad_input(argv, needle, capsys):
    with pytest.raises(SystemExit):
        diagnose.main(argv)
    assert needle in capsys.readouterr().err
