#!/usr/bin/env bash
# CPU A/Bs of DDPG settings on a small version of the paper's run: 32x32 images, batch 32,
# replay 1024 prefilled with 512, 32 worlds, 3,200 iterations with the eps / sigma / beta
# schedules scaled to 1,280 (paper: 50k and 20k). About 10 min per run on 2 cores.
#   AB=objective (default): --ddpg.actor_objective logit vs probability, both without the
#                           pre-tanh penalty, at fovy 40 deg -> experiments/results/cpu-ab/
#   AB=preact:              --ddpg.actor_preact_l2 0 vs 0.01, camera fovy 24 deg (the
#                           workspace fills more of the image) -> experiments/results/cpu-preact/
#   AB=workspace:           a 10 x 10 cm workspace (fovy 16 deg) vs the paper's 30 x 30 cm
#                           (fovy 24 deg), both without the penalty: does the loop learn when
#                           grasps succeed more often? -> experiments/results/cpu-workspace/
#   AB=l2:                  --ddpg.l2 1e-4 (default) vs 1e-3, as AB=preact's B: does a stronger
#                           L2 stop the critic memorising its 1,024 grasps? -> results/cpu-l2/
#   AB=share:               --ddpg.positive_share 0.5 with the paper's 1,024-grasp replay vs a
#                           4,096 one (holds every grasp of the run), both as AB=l2's A
#                           (its preact0.01 arm is the share-0 baseline) -> results/cpu-share/
#                           (its committed results came from other importance weights:
#                           docs/results.md)
#   AB=balanced:            AB=share's two arms again at the current code (weights that keep
#                           the rebalancing) -> results/cpu-share-balanced/
#   AB=balanced-rep:        positive_share 0 vs 0.5 (1,024 replay), both as AB=balanced's arms,
#                           at training seed $SEED (default 1): a replicate of the two
#                           seed-0 results -> results/cpu-share-balanced-seed$SEED/
# Each writes {A,B}/diagnose.* and metrics.jsonl, and summary.{json,md} (wce_mjx.lab.ab):
# greedy-phase success of the collected grasps (after the schedules end) with an exact
# two-sided Fisher test, and the actors' saturation.
# DIAG_ARGS is appended to diagnose (e.g. "--critic-auc 1000 --collect-batch 250").
#   usage: [AB=objective|preact|workspace|l2|share|balanced|balanced-rep] [SEED=1]
#          bash experiments/cpu_ab.sh [--skip-train]
set -euo pipefail
PY=${PY:-.venv/bin/python}
source "$(dirname "$0")/lib.sh"  # PY, small_run
AB=${AB:-objective}
case "$AB" in
  objective) RES=experiments/results/cpu-ab; names=(logit probability)
    common=(--env.camera.fovy_deg 40)  # the default field of view, not the cpu preset's 24
    flags=("--ddpg.actor_objective logit --ddpg.actor_preact_l2 0"
           "--ddpg.actor_objective probability --ddpg.actor_preact_l2 0") ;;
  preact) RES=experiments/results/cpu-preact; names=(preact0 preact0.01)
    common=(--env.camera.fovy_deg 24)
    flags=("--ddpg.actor_preact_l2 0" "--ddpg.actor_preact_l2 0.01") ;;
  workspace) RES=experiments/results/cpu-workspace; names=(ws05 preact0); common=()
    flags=("--env.workspace_half 0.05 --env.camera.fovy_deg 16 --ddpg.actor_preact_l2 0"
           "--env.camera.fovy_deg 24 --ddpg.actor_preact_l2 0") ;;  # preact0 = AB=preact's A
  l2) RES=experiments/results/cpu-l2; names=(preact0.01 l2-1e-3)
    common=(--env.camera.fovy_deg 24)  # preact0.01 = AB=preact's B
    flags=("--ddpg.actor_preact_l2 0.01 --ddpg.l2 1e-4" "--ddpg.actor_preact_l2 0.01 --ddpg.l2 1e-3") ;;
  share) RES=experiments/results/cpu-share; names=(share0.5 share0.5-buf4096)
    common=(--env.camera.fovy_deg 24 --ddpg.actor_preact_l2 0.01)
    flags=("--ddpg.positive_share 0.5" "--ddpg.positive_share 0.5 --ddpg.buffer_size 4096") ;;
  balanced) RES=experiments/results/cpu-share-balanced; names=(bal0.5 bal0.5-buf4096)
    common=(--env.camera.fovy_deg 24 --ddpg.actor_preact_l2 0.01)
    flags=("--ddpg.positive_share 0.5" "--ddpg.positive_share 0.5 --ddpg.buffer_size 4096") ;;
  balanced-rep) RES=experiments/results/cpu-share-balanced-seed${SEED:=1}
    names=(share0-s$SEED bal0.5-s$SEED)
    common=(--env.camera.fovy_deg 24 --ddpg.actor_preact_l2 0.01 --seed "$SEED")
    flags=("--ddpg.positive_share 0" "--ddpg.positive_share 0.5") ;;
  *) echo "AB must be objective, preact, workspace, l2, share, balanced or balanced-rep," \
          "got $AB" >&2; exit 2 ;;
esac
mkdir -p "$RES"
for i in 0 1; do
  name=${names[$i]}
  if [ "${1:-}" != --skip-train ]; then
    # shellcheck disable=SC2086
    small_run "cpu-ab-$name" 3200 "${common[@]}" ${flags[$i]}
  fi
  # shellcheck disable=SC2086
  $PY -m wce_mjx.lab.diagnose --run "cpu-ab-$name" --out "$RES/$name" --episodes 30 ${DIAG_ARGS:-}
  cp "experiments/runs/cpu-ab-$name/metrics.jsonl" "$RES/$name/"
done
label=variant; [ "$AB" = objective ] && label=actor_objective
$PY -m wce_mjx.lab.ab compare "$RES" "${names[@]}" --label "$label"
