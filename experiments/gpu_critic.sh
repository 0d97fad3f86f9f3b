#!/usr/bin/env bash
# The default critic at paper scale on one GPU (the paper preset, 1 seed, 50k iterations, no
# SL), in device calls that each return something on their own:
#   bash experiments/gpu_critic.sh train MIN   # train, or resume, for at most MIN minutes;
#                                              # exports the parameters once finished
#   bash experiments/gpu_critic.sh all MIN     # both in one call: train at most MIN minutes,
#                                              # export, Table I but SL, figures (no ablation)
#   bash experiments/gpu_critic.sh eval        # Table I's approaches but SL (100 episodes per
#                                              # block), the ablation and the figures, then the
#                                              # search benchmark of every critic
# Progress evaluations every 5,000 iterations (20 held-out placements per block, train and
# test blocks, and the critic's ROC AUC on 2,000 uniform random grasps). Extra train flags
# pass through to a fresh run (e.g. --net.critic paper with RUN=critic-paper). EVAL_ARGS is
# appended to the evaluations (e.g. EVAL_ARGS="--episodes 1" with --preset smoke: a CPU
# smoke test of the whole call).
# Provenance: put the local commit into the device command itself (WCE_COMMIT=<hash> ...): a
# $(git rev-parse HEAD) evaluated on the device need not name the commit that was carried.
# With $OUT set (device calls): $OUT/card.txt, $OUT/progress/ (the log as it comes), the run's
# parts ($OUT/run.tgz.part-*), the results ($OUT/paper.tar.gz) and $OUT/search.json.
set -euo pipefail
stage=${1:?usage: gpu_critic.sh train MIN | all MIN | eval}
shift
export RUN=${RUN:-critic-default}
export RES=${RES:-experiments/runs/$RUN-results}  # ignored: survives on a warm machine
if [ -n "${OUT:-}" ]; then
  nvidia-smi --query-gpu=name --format=csv,noheader > "$OUT/card.txt" 2>&1 || true
fi
case "$stage" in
  train)
    minutes=${1:?usage: gpu_critic.sh train MIN}
    shift
    EXPORT_UNFINISHED=0 bash "$(dirname "$0")/reproduce.sh" train --seeds 1 --sl_seeds 1 \
      --train_sl false --eval_auc_grasps 2000 --time-limit "$minutes" "$@" ;;
  all)  # one call: train for at most MIN minutes, export (finished or not), Table I but SL
    minutes=${1:?usage: gpu_critic.sh all MIN}
    shift
    bash "$(dirname "$0")/reproduce.sh" train --seeds 1 --sl_seeds 1 --train_sl false \
      --eval_auc_grasps 2000 --time-limit "$minutes" "$@"
    source "$(dirname "$0")/lib.sh"
    # shellcheck disable=SC2086
    $PY -m wce_mjx.evaluate --run "$RUN" --out "$RES" --approaches DDPG,CE,DDPG-CE,DDPG-WCE \
      ${EVAL_ARGS:-}
    $PY -m wce_mjx.figures --run "$RUN" --out "$RES"
    if [ -n "${OUT:-}" ]; then tar -czf "$OUT/results.tgz" "$RES"; fi ;;
  eval)
    bash "$(dirname "$0")/reproduce.sh" eval
    source "$(dirname "$0")/lib.sh"
    $PY -m wce_mjx.lab.bench search --out "${OUT:-experiments/results/bench}" 2>&1 \
      | grep --line-buffered -v "Failed to import" ;;
  *) echo "usage: gpu_critic.sh train MIN | all MIN | eval" >&2; exit 2 ;;
esac
