#!/usr/bin/env bash
# Why does the paper preset not learn? One device call that trains the paper's critic alone on
# uniform random grasps of the training blocks (python -m wce_mjx.lab.probe) and scores it on
# held-out ones (ROC AUC, log loss), with more or fewer grasps and successes per minibatch
# than DDPG's 1,024-grasp replay gives it. Probes, by name (PROBES, space-separated):
#   1k-half    1,024 grasps (DDPG's replay size), half of each minibatch successes  [default]
#   4k-half    4,096 grasps, half successes                                          [default]
#   20k        20,000 grasps, minibatches as drawn (~1.4% successes)
#   20k-half   20,000 grasps, half successes
#   100k, 100k-half, 100k-half-l2-0   100,000 grasps (~7 min each on an H100: too long for
#              one call with anything else)
# Measured on one H100 (aa5a877): 20k / 20k-half took ~150 s each (36 s to collect the grasps,
# 115 s for 5,000 updates with 10 scorings); held-out AUC 0.62 as drawn, 0.83 half successes.
# With TRAIN_MIN > 0 it then also trains the paper preset for that many minutes (reproduce.sh
# train, 1 seed, no SL) and diagnoses it (python -m wce_mjx.lab.diagnose); extra arguments go to
# that training (e.g. --ddpg.positive_share 0.5).
# Results go to $RES (default experiments/results/learning-probe); with $OUT set, the folder is
# also archived as $OUT/<basename of RES>.tgz after each piece (the device tool returns at most
# 8 files), so a machine taken back mid-call still returns what was done. Two variants in one
# call: give each its own RES and RUN (their $OUT/run.tgz.part-* overwrite each other; the
# .tgz archives hold what matters).
#   usage: [PROBES="1k-half 4k-half" or ""] [TRAIN_MIN=5] bash experiments/learning_probe.sh [train flags]
set -euo pipefail
source "$(dirname "$0")/lib.sh"  # carried wheels, PY
RES=${RES:-experiments/results/learning-probe}
RUN=${RUN:-learning-probe}
TRAIN_MIN=${TRAIN_MIN:-0}
PROBE_ARGS=${PROBE_ARGS:-}  # e.g. "--grasps 128 --env.camera.image_size 16" on a CPU (last wins)
mkdir -p "$RES"
t() {  # log a step; with $OUT set, first archive what is done so far
  if [ -n "${OUT:-}" ]; then tar -czf "$OUT/$(basename "$RES").tgz" -C "$(dirname "$RES")" \
    "$(basename "$RES")"; fi
  echo "== $(date +%T) $*"
}
probe() {  # probe NAME FLAGS...
  local name=$1; shift
  t "probe $name"
  # shellcheck disable=SC2086
  $PY -m wce_mjx.lab.probe --out "$RES/probe-$name" "$@" $PROBE_ARGS
}
PROBES=${PROBES-1k-half 4k-half}  # PROBES="" runs none
for name in $PROBES; do
  case "$name" in
    1k-half) probe "$name" --grasps 1024 --steps 3000 --success_share 0.5 ;;
    4k-half) probe "$name" --grasps 4096 --steps 3000 --success_share 0.5 ;;
    20k) probe "$name" --grasps 20000 --steps 5000 ;;
    20k-half) probe "$name" --grasps 20000 --steps 5000 --success_share 0.5 ;;
    100k) probe "$name" --grasps 100000 --steps 10000 --eval_every 1000 ;;
    100k-half) probe "$name" --grasps 100000 --steps 10000 --eval_every 1000 --success_share 0.5 ;;
    100k-half-l2-0) probe "$name" --grasps 100000 --steps 10000 --eval_every 1000 \
      --success_share 0.5 --l2 0 ;;
    *) echo "unknown probe $name (see the list at the top of $0)" >&2; exit 2 ;;
  esac
done
if [ "$TRAIN_MIN" != 0 ]; then  # reproduce.sh's train stage: log copies, export, run parts
  t train; rm -rf "experiments/runs/$RUN"
  RUN=$RUN RES=$RES/train bash "$(dirname "$0")/reproduce.sh" train --seeds 1 --train_sl false \
    --eval_every 0 --time-limit "$TRAIN_MIN" "$@"
  t diagnose  # with the critic scored as the probes score theirs (held-out ROC AUC)
  $PY -m wce_mjx.lab.diagnose --run "$RUN" --out "$RES/diagnose" --critic-auc "${CRITIC_AUC:-4000}"
fi
t done
