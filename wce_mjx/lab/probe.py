"""`python -m wce_mjx.lab.probe`: can the paper's critic learn grasp success from random grasps?

DDPG's critic starts from what the prefill and the early, nearly uniform exploration give it:
random grasps, about 1% of which succeed (`wce_mjx.lab.diagnose --random-grasps`). This probe
takes DDPG's loop out of the question: it collects `grasps` uniform random grasps on the
training blocks, trains the critic alone on them (BCE, Adam + L2, uniform minibatches, the
DDPG defaults), and scores it every `eval_every` updates on `heldout` other random grasps:
the ROC AUC of Q against the outcome (0.5 = chance) and the log loss against that of the
base-rate predictor. A critic that cannot rank held-out grasps above chance from this data
cannot steer an actor either; one that can says the failure lies in the loop.
Writes probe.json (and prints a table) into --out.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax

from wce_mjx import cli
from wce_mjx.config import ConfigError, EnvConfig, NetworkConfig
from wce_mjx.evaluator import uniform_grasps
from wce_mjx.stats import roc_auc


@dataclasses.dataclass(frozen=True)
class ProbeConfig:
    """The probe's data and training; the critic's settings default to DDPG's."""

    grasps: int = 20_000  # uniform random grasps to learn from (training blocks)
    heldout: int = 4_000  # other random grasps (new placements) to score on
    steps: int = 5_000  # critic updates
    batch_size: int = 256
    lr: float = 1e-3
    l2: float = 1e-4
    eval_every: int = 500
    # share of each minibatch drawn uniformly from the successful grasps (0 = uniform
    # minibatches, the data as it comes; 0.5 = half successes): does the critic fail for want
    # of positives? (Unlike the replay's `positive_share`, no prioritized replay here.)
    success_share: float = 0.0
    # worlds simulated at once (on a CPU at most evaluator.CPU_GRASP_BATCH: larger batches hung)
    collect_batch: int = 2_048
    seed: int = 0
    env: EnvConfig = EnvConfig()
    net: NetworkConfig = NetworkConfig()

    def validate(self) -> None:
        for name in ("grasps", "heldout", "steps", "batch_size", "eval_every", "collect_batch"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ConfigError(f"{name}: must be a positive integer, got {v!r}")
        if self.batch_size > self.grasps:
            raise ConfigError(f"batch_size: must be <= grasps ({self.grasps}), "
                              f"got {self.batch_size}")
        if not self.lr > 0:
            raise ConfigError(f"lr: must be > 0, got {self.lr}")
        if not self.l2 >= 0:
            raise ConfigError(f"l2: must be >= 0, got {self.l2}")
        if not 0.0 <= self.success_share < 1.0:
            raise ConfigError(f"success_share: must be in [0, 1), got {self.success_share}")
        self.env.validate()
        self.net.validate()


def critic_q(nets: Any, critic: Any, obs: jax.Array, action: jax.Array) -> jax.Array:
    """The critic's success probability of grasps: obs [n, S, S, 4], action [n, 3] -> [n]."""
    return nets.output(nets.q_logit_from_features(critic, nets.features(critic, obs), action))


def predict(q_of: Any, critic: Any, d: dict[str, np.ndarray], chunk: int = 1024) -> np.ndarray:
    """q_of(critic, obs, action) over grasps d (from `collect`) in chunks -> float [n] (host)."""
    return np.concatenate([np.asarray(q_of(critic, d["obs"][i:i + chunk],
                                           d["action"][i:i + chunk]))
                           for i in range(0, len(d["reward"]), chunk)])


def critic_scores(q: np.ndarray, y: np.ndarray, base_rate: float) -> dict[str, float]:
    """How well predictions q [n] in [0, 1] fit successes y [n]: ROC AUC, log loss, the log
    loss of always predicting base_rate (e.g. the training data's success rate), mean q."""
    qc = np.clip(q, 1e-7, 1 - 1e-7)
    base = np.clip(base_rate, 1e-7, 1 - 1e-7)
    ll = float(-np.mean(y * np.log(qc) + (1 - y) * np.log(1 - qc)))
    ll0 = float(-np.mean(y * np.log(base) + (1 - y) * np.log(1 - base)))
    return {"auc": roc_auc(q, y), "log_loss": ll, "base_rate_log_loss": ll0,
            "q_mean": float(np.mean(q))}


def run(cfg: ProbeConfig, progress: bool = True) -> dict[str, Any]:
    """Collect, train the critic, score it; the probe.json content."""
    from tqdm import tqdm

    from wce_mjx.ddpg import adam_l2
    from wce_mjx.env import GraspEnv
    from wce_mjx.networks import make_networks
    from wce_mjx.task import GraspTask

    cfg.validate()
    task = GraspTask(GraspEnv(cfg.env))
    nets = make_networks(cfg.net, task.obs_shape, task.action_dim, task.critic_output,
                         cfg.env)
    k_data, k_held, k_init, k_train = jax.random.split(jax.random.PRNGKey(cfg.seed), 4)
    t0 = time.time()
    train = uniform_grasps(task, k_data, cfg.grasps, min(cfg.collect_batch, cfg.grasps))
    held = uniform_grasps(task, k_held, cfg.heldout, min(cfg.collect_batch, cfg.heldout))
    collect_s = time.time() - t0
    _, critic = nets.init(k_init)
    tx = adam_l2(cfg.lr, cfg.l2)
    data = jax.device_put(train)
    pos_idx = jnp.asarray(np.flatnonzero(train["reward"] > 0.5))
    n_pos = int(round(cfg.success_share * cfg.batch_size)) if pos_idx.size else 0

    def loss_fn(p, obs, a, y):
        logit = nets.q_logit_from_features(p, nets.features(p, obs), a)
        return jnp.mean(optax.sigmoid_binary_cross_entropy(logit, y))

    @jax.jit
    def step(p, opt, k):
        k_any, k_pos = jax.random.split(k)
        idx = jax.random.randint(k_any, (cfg.batch_size - n_pos,), 0, cfg.grasps)
        if n_pos:  # a fixed share of successes in every minibatch
            idx = jnp.concatenate([idx, pos_idx[jax.random.randint(k_pos, (n_pos,), 0,
                                                                   pos_idx.size)]])
        loss, g = jax.value_and_grad(loss_fn)(p, data["obs"][idx], data["action"][idx],
                                              data["reward"][idx])
        upd, opt = tx.update(g, opt, p)
        return optax.apply_updates(p, upd), opt, loss

    q_of = jax.jit(lambda p, obs, a: critic_q(nets, p, obs, a))
    base = float(train["reward"].mean())

    def score(p, d):
        return critic_scores(predict(q_of, p, d), d["reward"], base)

    opt = tx.init(critic)
    curve = []
    t1 = time.time()
    for i, k in enumerate(tqdm(jax.random.split(k_train, cfg.steps), desc="critic",
                               disable=not progress), start=1):
        critic, opt, loss = step(critic, opt, k)
        if i % cfg.eval_every == 0 or i == cfg.steps:
            curve.append({"step": i, "train_loss": float(loss),
                          "train": score(critic, train), "heldout": score(critic, held)})
    return {"config": cli.to_dict(cfg), "positives": int(train["reward"].sum()),
            "heldout_positives": int(held["reward"].sum()), "collect_s": collect_s,
            "train_s": time.time() - t1, "curve": curve}


def markdown(rep: dict[str, Any], meta: dict[str, Any]) -> str:
    c = rep["config"]
    lines = [f"# Critic probe: {c['grasps']} random grasps ({rep['positives']} successes), "
             f"{c['heldout']} held out ({rep['heldout_positives']})", "",
             f"card: {meta.get('card', '?')}; commit: {meta.get('commit', '?')}; images "
             f"{c['env']['camera']['image_size']}; batch {c['batch_size']}; lr {c['lr']}; "
             f"l2 {c['l2']}; successes per minibatch "
             f"{'as drawn' if not c.get('success_share') else c['success_share']}.", "",
             "| updates | train AUC | held-out AUC | held-out log loss (base rate) | "
             "held-out mean Q |", "|---|---|---|---|---|"]
    for r in rep["curve"]:
        h = r["heldout"]
        lines.append(f"| {r['step']} | {r['train']['auc']:.3f} | {h['auc']:.3f} | "
                     f"{h['log_loss']:.4f} ({h['base_rate_log_loss']:.4f}) | {h['q_mean']:.4f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    cmd = cli.Command(
        prog="python -m wce_mjx.lab.probe",
        description="Train the paper's critic alone on uniform random grasps of the training "
                    "blocks and score it on held-out random grasps (ROC AUC, log loss): can it "
                    "learn where grasps succeed from the data DDPG starts with?")
    cmd.add_out("results folder (default experiments/results/probe)")
    cmd.add_configs(ProbeConfig)

    def body(args: Any) -> int:
        cfg = cli.apply(ProbeConfig(), cli.overrides(args, ProbeConfig))
        cfg.validate()
        return _write(run(cfg), Path(args.out or "experiments/results/probe"))

    return cmd.run(body, argv)


def _write(rep: dict[str, Any], out: Path) -> int:
    from wce_mjx.runs import provenance

    meta = provenance()
    out.mkdir(parents=True, exist_ok=True)
    (out / "probe.json").write_text(json.dumps({"meta": meta, **rep}, indent=2))
    text = markdown(rep, meta)
    (out / "probe.md").write_text(text)
    print(text)
    print(f"wrote {out}/probe.json, probe.md (collect {rep['collect_s']:.1f} s, "
          f"train {rep['train_s']:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
