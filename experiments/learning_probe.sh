#!/usr/bin/env bash
# Why does the paper preset not learn? One device call (estimated ~8 min; not yet run) that trains the paper's critic
# alone on uniform random grasps of the training blocks (python -m wce_mjx.probe) and scores
# it on held-out ones (ROC AUC, log loss), for more data than DDPG's 1,024-grasp replay ever
# holds and with more successes per minibatch:
#   20k / 100k grasps, minibatches as drawn (~1.3% successes) or half successes, L2 1e-4 or 0.
# A critic that cannot rank held-out grasps even from 100k of them (~1,300 successes) points
# at the network or its inputs; one that can, only with many grasps, points at the replay.
# With TRAIN_MIN > 0 it then also trains the paper preset for that many minutes (reproduce.sh
# train, 1 seed, no SL) and diagnoses it (python -m wce_mjx.diagnose); extra arguments go to
# that training.
# Results go to $RES (default experiments/results/learning-probe); with $OUT set, the folder is
# also archived as $OUT/learning-probe.tgz after each piece (the device tool returns at most 8
# files, and the probes alone write 10), so a machine taken back mid-call still returns what
# was done.
#   usage: [TRAIN_MIN=3.5] bash experiments/learning_probe.sh [extra train flags]
set -euo pipefail
source "$(dirname "$0")/lib.sh"  # carried wheels, PY
RES=${RES:-experiments/results/learning-probe}
RUN=${RUN:-learning-probe}
TRAIN_MIN=${TRAIN_MIN:-0}
PROBE_ARGS=${PROBE_ARGS:-}  # e.g. "--grasps 128 --env.camera.image_size 16" on a CPU (last wins)
mkdir -p "$RES"
t() {  # log a step; with $OUT set, first archive what is done so far
  if [ -n "${OUT:-}" ]; then tar -czf "$OUT/learning-probe.tgz" -C "$(dirname "$RES")" \
    "$(basename "$RES")"; fi
  echo "== $(date +%T) $*"
}
probe() {  # probe NAME FLAGS...
  local name=$1; shift
  t "probe $name"
  # shellcheck disable=SC2086
  $PY -m wce_mjx.probe --out "$RES/probe-$name" "$@" $PROBE_ARGS
}
probe 20k --grasps 20000 --steps 5000
probe 20k-half --grasps 20000 --steps 5000 --positive_share 0.5
probe 100k --grasps 100000 --steps 10000 --eval_every 1000
probe 100k-half --grasps 100000 --steps 10000 --eval_every 1000 --positive_share 0.5
probe 100k-half-l2-0 --grasps 100000 --steps 10000 --eval_every 1000 --positive_share 0.5 --l2 0
if [ "$TRAIN_MIN" != 0 ]; then  # reproduce.sh's train stage: log copies, export, run parts
  t train; rm -rf "experiments/runs/$RUN"
  RUN=$RUN RES=$RES/train bash "$(dirname "$0")/reproduce.sh" train --seeds 1 --train_sl false \
    --eval_every 0 --time-limit "$TRAIN_MIN" "$@"
  t diagnose; $PY -m wce_mjx.diagnose --run "$RUN" --out "$RES/diagnose"
fi
t done
