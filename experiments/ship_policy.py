"""Ship a trained run's parameters in the repository: `experiments/policies/<name>/`.

    python experiments/ship_policy.py --run RUN --name NAME      (one run: one seed per folder)

Writes the run's kept files (`wce_mjx.runs.copy_run`: config.json, logs, the exported
parameters; no checkpoints, no replay) and `check.json`, one prediction recorded on this
machine: the actor's action and the critic's Q of every seed on one fixed observation (the
first placement of the set's first test object on Table I's placements). tests/test_policies.py
loads every shipped policy and checks its parameters' shapes and that prediction, so a change
that breaks loading or alters what the networks compute fails there. Evaluate a shipped
policy with `make eval RUN=experiments/policies/NAME ARGS="--episodes 5"`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from wce_mjx import evaluator, params, runs  # noqa: E402
from wce_mjx.config import EvalConfig  # noqa: E402
from wce_mjx.env import GraspEnv  # noqa: E402

POLICIES = ROOT / "experiments" / "policies"


def probe(policy: Path) -> dict:
    """The fixed observation of a policy's set and every seed's action and Q on it."""
    loaded = params.load_runs([policy])
    env = GraspEnv(loaded["config"].env)
    test = env.objects.split_ids("test") or env.block_ids
    ep = evaluator.make_episodes(env, EvalConfig(episodes=1), (test[0],))
    actions = evaluator.seed_actor(loaded["nets"], loaded["actor"], ep.obs)[:, 0]  # [S, 3]
    q = jax.vmap(lambda c, a: loaded["nets"].critic(c, ep.obs, a[None])[0])(
        loaded["critic"], actions)
    return {"block_id": int(test[0]), "placement_seed": EvalConfig().placement_seed,
            "pose": [float(x) for x in np.asarray(ep.states.pose[0])],
            "actions": np.asarray(actions).tolist(), "q": np.asarray(q).tolist(),
            "seeds": loaded["seeds"]}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--run", required=True, help="the run folder (or a kept seed folder)")
    p.add_argument("--name", required=True, help="folder name under experiments/policies/")
    args = p.parse_args()
    sources = runs.resolve_runs(args.run)
    if len(sources) != 1:
        raise SystemExit("ship one run at a time (several seeds: one policy folder each)")
    src = sources[0]
    if (src / "checkpoints").exists():  # a kept seed (reproduce's seeds/) is exported already
        params.export(src)
    dst = runs.copy_run(src, POLICIES / args.name)
    check = {**probe(dst), "recorded_on": runs.provenance()}
    (dst / "check.json").write_text(json.dumps(check, indent=2))
    size = sum(f.stat().st_size for f in dst.rglob("*") if f.is_file())
    print(f"shipped {src} -> {dst} ({size / 2**20:.2f} MiB); check.json: {check['actions']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
