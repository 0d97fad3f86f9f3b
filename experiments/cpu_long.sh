#!/usr/bin/env bash
# Does the small CPU run keep learning past 3,200 iterations? AB=balanced-rep's positive_share
# 0.5 arm (cpu_ab.sh: 32x32 images, batch 32, 1,024 replay, 32 worlds, schedules over 1,280
# iterations, training seed $SEED, default 1) trained 3x as long, 9,600 iterations, then
# diagnosed (~28 min on 2 cores: 25 to train, 1.5 each to compile and to diagnose). Writes
# experiments/results/cpu-long-bal0.5-s$SEED/: metrics.jsonl, diagnose.*, and windows.{json,md}
# (collected-grasp success per 1,600 iterations after the schedules end; 320 grasps per chunk).
#   usage: [SEED=1] bash experiments/cpu_long.sh [--skip-train]
set -euo pipefail
PY=${PY:-.venv/bin/python}
source "$(dirname "$0")/lib.sh"  # PY, small_run
SEED=${SEED:-1}
RUN=cpu-long-bal0.5-s$SEED
RES=experiments/results/$RUN
mkdir -p "$RES"
if [ "${1:-}" != --skip-train ]; then
  small_run "$RUN" 9600 --env.camera.fovy_deg 24 --ddpg.actor_preact_l2 0.01 --seed "$SEED" \
    --ddpg.positive_share 0.5
fi
$PY -m wce_mjx.lab.diagnose --run "$RUN" --out "$RES" --episodes 30 ${DIAG_ARGS:---critic-auc 1000 --collect-batch 250}
cp "experiments/runs/$RUN/metrics.jsonl" "$RES/"
$PY -m wce_mjx.lab.ab windows "$RES" --late-after 1280 --width 1600
