#!/usr/bin/env bash
# Why does the paper preset not learn? One device call (~9 min) that answers in order:
#   1. the critic alone on 20,000 uniform random grasps (python -m wce_mjx.probe), with
#      minibatches as drawn and with half successes: can it rank held-out grasps (ROC AUC)?
#   2. the paper preset trained for TRAIN_MIN minutes (default 3.5; probability objective, the
#      default), then exported and diagnosed (python -m wce_mjx.diagnose): does the actor leave
#      the corners, does the critic find the block?
#   3. if time is left, the probe on 100,000 grasps.
# Results go to $RES (default $OUT/learning-probe, or experiments/results/learning-probe),
# each piece as it finishes, so a machine taken back mid-call still returns what was done.
#   usage: bash experiments/learning_probe.sh [extra train flags]
set -euo pipefail
source "$(dirname "$0")/lib.sh"  # carried wheels, PY
RES=${RES:-${OUT:+$OUT/learning-probe}}
RES=${RES:-experiments/results/learning-probe}
RUN=${RUN:-learning-probe}
TRAIN_MIN=${TRAIN_MIN:-3.5}
PROBE_ARGS=${PROBE_ARGS:-}  # e.g. "--env.camera.image_size 16 --collect_batch 64" on a CPU
mkdir -p "$RES"
t() { echo "== $(date +%T) $*"; }
t probe 20k; $PY -m wce_mjx.probe --out "$RES/probe-20k" --grasps 20000 --steps 5000 $PROBE_ARGS
t probe 20k half; $PY -m wce_mjx.probe --out "$RES/probe-20k-half" --grasps 20000 --steps 5000 \
  --positive_share 0.5 $PROBE_ARGS
t train; rm -rf "experiments/runs/$RUN"
( while sleep 10; do cp "experiments/runs/$RUN/metrics.jsonl" "$RES/" 2>/dev/null || true; done ) &
copier=$!
rc=0
$PY -m wce_mjx.train --preset paper --seeds 1 --run_name "$RUN" --train_sl false \
  --eval_every 0 --time-limit "$TRAIN_MIN" "$@" || rc=$?
kill $copier 2>/dev/null || true
cp "experiments/runs/$RUN/metrics.jsonl" "experiments/runs/$RUN/config.json" "$RES/"
[ "$rc" = 0 ] || [ "$rc" = 130 ] || exit "$rc"  # 130: stopped by --time-limit, resumable
t export; $PY -m wce_mjx.train --export "$RUN"
t diagnose; $PY -m wce_mjx.diagnose --run "$RUN" --out "$RES/diagnose"
t probe 100k; $PY -m wce_mjx.probe --out "$RES/probe-100k" --grasps 100000 --steps 10000 \
  --eval_every 1000 $PROBE_ARGS
t done
