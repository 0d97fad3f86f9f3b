#!/usr/bin/env bash
# CPU A/B of --ddpg.actor_objective (logit vs probability) on a small version of the paper's
# run: 32x32 images, batch 32, replay 1024 prefilled with 512, 32 worlds, 3,200 iterations
# with the eps / sigma / beta schedules scaled to 1,280 (paper: 50k and 20k). About 10 min
# per run on 2 cores. Writes experiments/results/cpu-ab/{logit,probability}/diagnose.* and
# summary.{json,md}: greedy-phase success of the collected grasps (after the schedules end)
# with an exact two-sided Fisher test, and the actors' saturation.
#   usage: bash experiments/cpu_ab.sh [--skip-train]
set -euo pipefail
PY=${PY:-.venv/bin/python}
RES=experiments/results/cpu-ab
mkdir -p "$RES"
for obj in logit probability; do
  if [ "${1:-}" != --skip-train ]; then
    rm -rf "experiments/runs/cpu-ab-$obj"
    $PY -m wce_mjx.train --preset smoke --run_name "cpu-ab-$obj" --train_sl false \
      --eval_every 0 --ddpg.iterations 3200 --ddpg.batch_size 32 --ddpg.buffer_size 1024 \
      --ddpg.prefill 512 --ddpg.num_envs 32 --ddpg.per_beta_iters 1280 --ddpg.eps_iters 1280 \
      --ddpg.sigma_iters 1280 --chunk 320 --checkpoint_every 3200 --sl.iterations 320 \
      --ddpg.actor_objective "$obj"
  fi
  $PY -m wce_mjx.diagnose --run "cpu-ab-$obj" --out "$RES/$obj" --episodes 30
  cp "experiments/runs/cpu-ab-$obj/metrics.jsonl" "$RES/$obj/"
done
$PY - "$RES" <<'PYEOF'
import json, math, sys
from pathlib import Path
res = Path(sys.argv[1])
def fisher(a, n1, b, n2):  # two-sided exact test of a/n1 vs b/n2
    k, n = a + b, n1 + n2
    p = lambda x: math.comb(n1, x) * math.comb(n2, k - x) / math.comb(n, k)
    obs = p(a)
    return sum(p(x) for x in range(max(0, k - n2), min(k, n1) + 1) if p(x) <= obs * (1 + 1e-9))
out, rows = {}, []
for obj in ("logit", "probability"):
    recs = [json.loads(l) for l in (res / obj / "metrics.jsonl").read_text().splitlines()]
    recs = [r for r in recs if r["phase"] == "ddpg"]
    late = [r for r in recs if r["iteration"] > 1280]  # schedules ended: eps 0.05
    n = 320 * len(late)  # 320 grasps per logged chunk
    s = round(sum(r["explore_reward"] * 320 for r in late))
    diag = json.loads((res / obj / "diagnose.json").read_text())["seeds"][0]
    out[obj] = {"late_grasps": n, "late_successes": s, "late_rate": s / n,
                "saturated_final": recs[-1]["actor_saturated"], **diag}
out["fisher_p"] = fisher(out["logit"]["late_successes"], out["logit"]["late_grasps"],
                         out["probability"]["late_successes"], out["probability"]["late_grasps"])
(res / "summary.json").write_text(json.dumps(out, indent=2))
lines = ["| actor_objective | collected-grasp success, iterations 1,281-3,200 | actor saturated "
         "(diagnose) | actor / best-uniform / uniform distance to COM (m) |", "|---|---|---|---|"]
for obj in ("logit", "probability"):
    o = out[obj]
    lines.append(f"| {obj} | {o['late_successes']}/{o['late_grasps']} = {100*o['late_rate']:.2f}% | "
                 f"{100*o['actor_saturated']:.0f}% | {o['actor_dist_to_com_m']:.3f} / "
                 f"{o['best_uniform_dist_to_com_m']:.3f} / {o['uniform_dist_to_com_m']:.3f} |")
lines.append(f"\nFisher exact test, two-sided: p = {out['fisher_p']:.3g}.")
(res / "summary.md").write_text("\n".join(lines) + "\n")
print("\n".join(lines))
PYEOF
