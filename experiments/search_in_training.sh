#!/usr/bin/env bash
# Search inside training: train, evaluate and compare the modes of
# --ddpg.search_in_training (off = the paper, explore, distill, both) into
# experiments/results/search-in-training/ (modes.md/json, curves.csv/png, timing.md/json).
#
#   bash experiments/search_in_training.sh sweep [train flags]       # 1. distill_weight
#   bash experiments/search_in_training.sh train MODE [train flags]  # 2. per mode
#   bash experiments/search_in_training.sh eval MODE                 # 3. per mode
#   bash experiments/search_in_training.sh report                    # 4. wce_mjx.lab.compare
#
# sweep: 1-seed runs sit-sweep-w<W> of mode distill at each weight of $WEIGHTS, with progress
#   evaluations; the weight whose final progress wce_success is best is written to
#   $RES/distill_weight.json. Progress evaluations use held-out placements of the TRAINING
#   blocks only, so the test blocks play no part in the choice.
# train MODE: run sit-MODE ($SEEDS seeds, --preset paper, --eval_every 5000 --eval_episodes 20,
#   --train_sl false: SL does not depend on the mode), with the swept distill_weight for
#   distill and both. Mode off is the run $OFF_RUN (default `paper`, from reproduce.sh): a
#   finished one is reused as it is, a stopped one resumed, a missing one trained here.
# eval MODE: python -m wce_mjx.evaluate --run sit-MODE --out $RES/MODE (approaches
#   $APPROACHES, default DDPG,CE,DDPG-CE,DDPG-WCE: SL is not trained per mode; $EVAL_ARGS
#   appended). For off, an evaluation in
#   $OFF_RES (default experiments/results/paper) that has table1_outcomes.npz is reused when
#   EVAL_ARGS is empty (set REEVAL_OFF=1 to evaluate into $RES/off instead).
# report: python -m wce_mjx.lab.compare over the modes of $MODES that have been evaluated, against
#   off; it stops with a message if their evaluation configs differ.
# Train flags pass through to `python -m wce_mjx.train` after the defaults above (the mode flags
# come last), e.g. `--preset smoke --eval_every 64` for a CPU smoke test (with
# EVAL_ARGS="--episodes 1"). A run folder that has summary.json is finished and skipped; one
# with config.json alone is resumed (then only --time-limit is passed on).
#
# Environment: RES (results folder, default experiments/results/search-in-training), SEEDS (5),
# WEIGHTS ("0.1 1 10"), MODES ("off explore distill both", for report), OFF_RUN, OFF_RES,
# APPROACHES, EVAL_ARGS, REEVAL_OFF, PREFIX (run folders PREFIX-MODE, default sit), PY.
#
# Through the device tool (one command of at most 10 minutes per call): one stage per call,
# with `--time-limit 7` on sweep and train (minutes for the whole stage: the sweep shares it
# among its runs), e.g. the calls
#   bash experiments/search_in_training.sh sweep --time-limit 7          (until it exits 0)
#   bash experiments/search_in_training.sh train explore --time-limit 7  (until it exits 0)
#   bash experiments/search_in_training.sh eval explore
# for each mode (train off does nothing when $OFF_RUN is finished), then `report` anywhere.
# A stage cut short exits with status 130 and says so; call it again to continue. A stopped
# run resumes from its checkpoints (replay buffer included, too large to carry), so only on
# the same warm machine (experiments/runs/ stays there between calls). With $OUT set,
# the run logs are copied to $OUT/progress/ every 15 s, `train` leaves $OUT/run-<name>.tar in
# 15 MiB parts run-<name>.tar.part-aa, -ab, ... (config, metrics, summary, exported parameters:
# `cat run-<name>.tar.part-* | tar -x -C experiments/runs` and carry it if `eval` must run on
# a fresh machine), and every stage leaves $RES as
# $OUT/search-in-training.tar.gz. On a machine with the carried wheels in .whl/, they are
# installed first (see ../shared/tools/gpu-wheels). `report` needs no accelerator.
set -euo pipefail
stage=${1:-}
shift || true
RES=${RES:-experiments/results/search-in-training}
SEEDS=${SEEDS:-5}
WEIGHTS=${WEIGHTS:-0.1 1 10}
MODES=${MODES:-off explore distill both}
OFF_RUN=${OFF_RUN:-paper}
OFF_RES=${OFF_RES:-experiments/results/paper}
APPROACHES=${APPROACHES:-DDPG,CE,DDPG-CE,DDPG-WCE}  # SL does not depend on the mode
EVAL_ARGS=${EVAL_ARGS:-}
PREFIX=${PREFIX:-sit}  # run folders $PREFIX-MODE, $PREFIX-sweep-w<W> under experiments/runs/
case "$stage" in
  sweep|report) ;;
  train|eval)
    MODE=${1:-}; shift || true
    case "$MODE" in off|explore|distill|both) ;;
      *) echo "usage: $0 $stage off|explore|distill|both" >&2; exit 2 ;; esac ;;
  *) echo "usage: $0 sweep|train MODE|eval MODE|report [train flags]" >&2; exit 2 ;;
esac
mkdir -p "$RES"
source "$(dirname "$0")/lib.sh"  # carried wheels, PY, stamp
LIMIT=  # --time-limit of the whole stage (minutes), taken out of the train flags
FLAGS=()
while [ $# -gt 0 ]; do
  case "$1" in
    --time-limit) LIMIT=$2; shift ;;
    --time-limit=*) LIMIT=${1#*=} ;;
    *) FLAGS+=("$1") ;;
  esac
  shift
done
T0=$(date +%s)
run_name() { if [ "$1" = off ]; then echo "$OFF_RUN"; else echo "$PREFIX-$1"; fi; }
res_of() {  # the results folder of a mode
  if [ "$1" = off ] && [ ! -f "$RES/off/table1.json" ]; then echo "$OFF_RES"; else echo "$RES/$1"; fi
}
pack() {  # leave $RES in $OUT (results come back even if a later stage is cut short)
  case "$RES" in
    "${OUT:-/nonexistent}"*) ;;
    *) if [ -n "${OUT:-}" ]; then
         tar -C "$(dirname "$RES")" -czf "$OUT/search-in-training.tar.gz" "$(basename "$RES")"
       fi ;;
  esac
}
if [ -n "${OUT:-}" ]; then  # a device may be taken back mid-run: keep the runs' logs in $OUT
  keep() {
    for d in experiments/runs/"$PREFIX"-* "experiments/runs/$OFF_RUN"; do
      [ -f "$d/metrics.jsonl" ] || continue
      mkdir -p "$OUT/progress/${d##*/}"
      cp "$d/metrics.jsonl" "$d/config.json" "$OUT/progress/${d##*/}/" 2>/dev/null || true
    done
  }
  ( while sleep 15; do keep; done ) &
  copier=$!
  trap 'kill $copier 2>/dev/null; keep; pack' EXIT
fi
prov=$RES/provenance.json
[ -f "$prov" ] || echo '{}' > "$prov"
RC=0
TRAINED=0  # set once this call has started a training run
run_stage() {  # run_stage NAME CMD...; RC = 130 if stopped by --time-limit (resumable)
  local name=$1; shift
  local t0; t0=$(date +%s)
  RC=0
  echo "== $name: $*"
  "$@" || RC=$?
  stamp "$name" "$(( $(date +%s) - t0 ))"
  if [ "$RC" = 130 ]; then echo "== $name stopped early (resumable)"
  elif [ "$RC" != 0 ]; then exit "$RC"; fi
}
train_run() {  # train_run STAGE NAME FLAGS...: train a new run or resume a stopped one
  local name=$2 lim=()
  if [ -f "experiments/runs/$name/summary.json" ]; then
    echo "== $1: experiments/runs/$name is finished"; RC=0; return
  fi
  if [ -n "$LIMIT" ]; then  # what is left of the stage's minutes
    local left; left=$(awk -v l="$LIMIT" -v s=$(( $(date +%s) - T0 )) 'BEGIN { print l - s / 60 }')
    if [ "$TRAINED" = 1 ] && awk -v x="$left" 'BEGIN { exit !(x < 1) }'; then
      echo "== $1: less than a minute of --time-limit $LIMIT left"; RC=130; return
    fi
    if awk -v x="$left" 'BEGIN { exit !(x <= 0) }'; then left=0.01; fi
    lim=(--time-limit "$left")
  fi
  TRAINED=1
  if [ -f "experiments/runs/$name/config.json" ]; then
    run_stage "$1" $PY -m wce_mjx.train --resume "$name" "${lim[@]}"
  else
    run_stage "$1" $PY -m wce_mjx.train --preset paper --run_name "$name" --eval_every 5000 \
      --eval_episodes 20 --train_sl false "${@:3}" "${lim[@]}"
  fi
}
keep_logs() {  # keep_logs RUN DIR: the run's config, metrics (and summary) beside its results
  if [ ! -f "experiments/runs/$1/metrics.jsonl" ]; then return; fi
  mkdir -p "$2"
  cp "experiments/runs/$1/metrics.jsonl" "experiments/runs/$1/config.json" "$2/"
  if [ -f "experiments/runs/$1/summary.json" ]; then cp "experiments/runs/$1/summary.json" "$2/"; fi
}

case "$stage" in
sweep)
  cands=()
  for w in $WEIGHTS; do
    train_run "sweep-w$w" "$PREFIX-sweep-w$w" --seeds 1 "${FLAGS[@]}" \
      --ddpg.search_in_training distill --ddpg.distill_weight "$w"
    keep_logs "$PREFIX-sweep-w$w" "$RES/sweep/w$w"
    if [ "$RC" = 130 ]; then
      echo "sweep unfinished at weight $w: run the same command again to continue"; exit 130
    fi
    cands+=("$w" "$RES/sweep/w$w/metrics.jsonl")
  done
  $PY - "$RES/distill_weight.json" "${cands[@]}" <<'PYEOF'
import json, sys
from wce_mjx.lab.compare import sweep_choice
out, rest = sys.argv[1], sys.argv[2:]
choice = sweep_choice(dict(zip(rest[::2], rest[1::2])))
json.dump(choice, open(out, "w"), indent=2)
print(json.dumps(choice, indent=2))
PYEOF
  ;;
train)
  name=$(run_name "$MODE")
  extra=(--ddpg.search_in_training "$MODE")
  if [ "$MODE" = distill ] || [ "$MODE" = both ]; then
    if [ -f "$RES/distill_weight.json" ]; then
      w=$($PY -c 'import json, sys; print(json.load(open(sys.argv[1]))["distill_weight"])' \
        "$RES/distill_weight.json")
      extra+=(--ddpg.distill_weight "$w")
    else
      echo "warning: no $RES/distill_weight.json (run the sweep stage first); using the" \
        "default distill_weight" >&2
    fi
  fi
  train_run "train-$MODE" "$name" --seeds "$SEEDS" "${FLAGS[@]}" "${extra[@]}"
  stopped=$RC
  # export what this call trained (re-exporting the same step fails); a reused run may have
  # export/ alone
  if [ -d "experiments/runs/$name/checkpoints" ] \
      && { [ "$TRAINED" = 1 ] || [ ! -d "experiments/runs/$name/export" ]; }; then
    run_stage "export-$MODE" $PY -m wce_mjx.train --export "$name"
  fi
  keep_logs "$name" "$RES/$MODE"
  if [ -n "${OUT:-}" ]; then
    files=()
    for f in config.json metrics.jsonl summary.json export; do
      if [ -e "experiments/runs/$name/$f" ]; then files+=("$name/$f"); fi
    done
    if [ ${#files[@]} -gt 0 ]; then  # in parts of 15 MiB: the device returns files <= 16 MiB
      tar -C experiments/runs -cf - "${files[@]}" | split -b 15m - "$OUT/run-$name.tar.part-"
    fi
  fi
  if [ "$stopped" = 130 ]; then
    echo "$name unfinished: run the same command again to continue"; exit 130
  fi
  ;;
eval)
  if [ "$MODE" = off ] && [ -z "$EVAL_ARGS" ] && [ -z "${REEVAL_OFF:-}" ] \
      && [ -f "$OFF_RES/table1_outcomes.npz" ]; then
    echo "== eval-off: reusing $OFF_RES (set REEVAL_OFF=1 to evaluate into $RES/off)"
  else
    name=$(run_name "$MODE")
    # shellcheck disable=SC2086
    run_stage "eval-$MODE" $PY -m wce_mjx.evaluate --run "$name" --out "$RES/$MODE" \
      --approaches "$APPROACHES" $EVAL_ARGS
    keep_logs "$name" "$RES/$MODE"
  fi
  ;;
report)
  runs=()
  for m in $MODES; do
    d=$(res_of "$m")
    if [ -f "$d/table1.json" ]; then runs+=("$m=$d"); else echo "skip $m: no $d/table1.json"; fi
  done
  run_stage report $PY -m wce_mjx.lab.compare "${runs[@]}" --reference off --out "$RES"
  ;;
esac
echo "done: $RES"
