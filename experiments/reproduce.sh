#!/usr/bin/env bash
# Reproduce the paper at full scale on one GPU: DDPG with 5 seeds (one vmapped program) and SL
# (1 seed: --sl_seeds) on the paper preset, then Table I (SL, DDPG, CE, DDPG-CE, DDPG-WCE;
# 100 episodes per block, all 18 blocks), the ablation (Figs. 4, 5), Figs. 1, 2 and the
# training curves, with provenance (commit, card, wall-clock of each stage) in provenance.json.
#
#   bash experiments/reproduce.sh all   [train flags]   # everything in one go
#   bash experiments/reproduce.sh train [train flags]   # stage 1: train, export the parameters
#   bash experiments/reproduce.sh eval                  # stage 2: evaluate an exported run
# Train flags pass through to `python -m wce_mjx.train`, e.g. `--time-limit 6` (stop with a
# checkpoint after 6 minutes and evaluate what there is) or `--seeds 1`. If the run folder
# experiments/runs/$RUN exists, `train` resumes it instead (only --time-limit is passed on),
# so a run cut short by --time-limit continues with the same command.
#
# Results: experiments/results/paper/ (and, when $OUT is set, as one archive $OUT/paper.tar.gz
# plus $OUT/run.tgz.part-aa, -ab, ...: the run's config, metrics and exported parameters, ~45 MB
# for 5 seeds, in 15 MiB parts; `cat run.tgz.part-* | tar -xz -C experiments/runs` unpacks them).
# A run that `train` stopped early (--time-limit) also packs its newest checkpoints (the whole
# training state, replay included; on one H100 at iteration 25,000 a 20,000-grasp replay's
# checkpoint was 22 MB on disk), without the export if both would pass PACK_LIMIT_MB, and
# not at all if the checkpoints alone would. Then it can continue on another machine: unpack
# the parts into an ignored folder of the repo, carry it, and point CARRY_IN at it (default
# .run_in); `train` unpacks it when experiments/runs/$RUN does not exist and resumes.
# EXPORT_UNFINISHED=0 makes `train` skip the export of a run that --time-limit stopped (~25 s
# a call on an H100) when the next call resumes it on the same warm machine; the finishing
# call exports (`all` always exports: its evaluation needs the parameters).
# The device tool runs one command for at most 10 minutes: if training does not fit with the
# evaluation, run `train` in one call and `eval` in the next, with the returned run parts
# unpacked into experiments/runs/ and carried. On a machine with the carried wheels in .whl/,
# they are installed first (see ../shared/tools/gpu-wheels).
set -euo pipefail
stage=${1:-all}
shift || true
RUN=${RUN:-paper}                      # run folder name under experiments/runs/
RES=${RES:-experiments/results/paper}  # results folder
EVAL_ARGS=${EVAL_ARGS:-}               # e.g. "--episodes 2" for a CPU smoke test
CARRY_IN=${CARRY_IN:-.run_in}          # carried run.tgz.part-* of a run stopped elsewhere
EXPORT_UNFINISHED=${EXPORT_UNFINISHED:-1}  # 0: a run stopped by --time-limit is not exported
PACK_LIMIT_MB=${PACK_LIMIT_MB:-60}     # an unfinished run packs its checkpoints only below this
                                       # (PACK_LIMIT_KB, if set, overrides it: for tests)
mkdir -p "$RES"
source "$(dirname "$0")/lib.sh"  # carried wheels, PY, stamp
if [ -n "${OUT:-}" ]; then  # a device may be taken back mid-run: keep the run's log in $OUT
  mkdir -p "$OUT/progress"
  keep() { cp "experiments/runs/$RUN/metrics.jsonl" "experiments/runs/$RUN/config.json" \
    "$OUT/progress/" 2>/dev/null || true; }
  ( while sleep 15; do keep; done ) &
  copier=$!
  trap 'kill $copier 2>/dev/null; keep' EXIT
fi
prov=$RES/provenance.json
[ -f "$prov" ] || echo '{}' > "$prov"
run_stage() {  # run_stage NAME CMD...  (exit status 130 = stopped by --time-limit: go on)
  local name=$1; shift
  local t0 rc=0; t0=$(date +%s)
  echo "== $name: $*"
  "$@" || rc=$?
  last_rc=$rc
  stamp "$name" "$(( $(date +%s) - t0 ))"
  if [ "$rc" = 130 ]; then echo "== $name stopped early (resumable): $RUN is not finished"
  elif [ "$rc" != 0 ]; then exit "$rc"; fi
}
pack_run() {  # $OUT/run.tgz.part-*: config, metrics, exports; if unfinished, newest checkpoints
  local base=() export=() ckpts=() f d step
  for f in config.json metrics.jsonl summary.json segments.jsonl; do
    [ -e "experiments/runs/$RUN/$f" ] && base+=("$RUN/$f")
  done
  [ -e "experiments/runs/$RUN/export" ] && export=("$RUN/export")
  if [ "$1" = unfinished ]; then
    for d in "experiments/runs/$RUN"/checkpoints/*/; do
      step=$(find "$d" -mindepth 1 -maxdepth 1 -type d -regex '.*/[0-9]+' -printf '%f\n' \
             | sort -n | tail -1)
      [ -n "$step" ] && ckpts+=("$RUN/checkpoints/$(basename "$d")/$step")
    done
  fi
  # A call carries at most 64 MiB, so an unfinished run's checkpoints travel only below
  # PACK_LIMIT_MB packed: first with the export, then without it (the resumed run exports
  # again), else they are left out (resume on this machine while it is warm). Orbax already
  # compresses them (a 20,000-grasp replay: 22 MB on disk), so beyond 4x the limit on disk
  # the gzip is not tried.
  local limit_kb=${PACK_LIMIT_KB:-$((PACK_LIMIT_MB * 1024))}
  try_pack() {
    local kb; kb=$(cd experiments/runs && du -skc "$@" | tail -1 | cut -f1)
    [ "$kb" -le $((4 * limit_kb)) ] || return 1
    tar -C experiments/runs -czf "$OUT/run.tgz" "$@"
    [ "$(stat -c %s "$OUT/run.tgz")" -le $((limit_kb * 1024)) ]
  }
  if [ ${#ckpts[@]} -eq 0 ]; then
    tar -C experiments/runs -czf "$OUT/run.tgz" "${base[@]}" "${export[@]}"
  elif try_pack "${base[@]}" "${export[@]}" "${ckpts[@]}"; then
    echo "== packed the checkpoints${export[*]:+ and the export}"
  elif [ ${#export[@]} -gt 0 ] && try_pack "${base[@]}" "${ckpts[@]}"; then
    echo "== packed the checkpoints; the export is left out (too large with them)"
  else
    echo "== checkpoints too large to carry: left out; resume on this machine while it is warm"
    tar -C experiments/runs -czf "$OUT/run.tgz" "${base[@]}" "${export[@]}"
  fi
  # in parts of 15 MiB (the device tool returns files of at most 16 MiB)
  split -b 15m "$OUT/run.tgz" "$OUT/run.tgz.part-" && rm "$OUT/run.tgz"
}
if [ "$stage" = all ] || [ "$stage" = train ]; then
  mkdir -p experiments/runs
  if [ ! -e "experiments/runs/$RUN" ] && ls "$CARRY_IN"/run.tgz.part-* >/dev/null 2>&1; then
    echo "== unpacking the carried run: $CARRY_IN/run.tgz.part-* -> experiments/runs/"
    cat "$CARRY_IN"/run.tgz.part-* | tar -xz -C experiments/runs
  fi
  if [ -f "experiments/runs/$RUN/config.json" ]; then  # a stopped run: continue it
    limit=()
    while [ $# -gt 0 ]; do
      if [ "$1" = --time-limit ]; then limit=(--time-limit "$2"); shift; fi
      shift
    done
    run_stage train $PY -m wce_mjx.train --resume "$RUN" "${limit[@]}"
  else
    # SL is one baseline agent in the paper, and each SL seed costs ~150 s on an H100: 1 seed
    run_stage train $PY -m wce_mjx.train --preset paper --seeds 5 --sl_seeds 1 --run_name "$RUN" \
      --eval_every 5000 --eval_episodes 20 "$@"
  fi
  train_rc=$last_rc
  if [ "$train_rc" = 130 ] && [ "$EXPORT_UNFINISHED" = 0 ] && [ "$stage" = train ]; then
    # the next call resumes on this (warm) machine: skip the ~25 s export, and drop an older
    # one, which no longer matches the checkpoints
    echo "== export skipped (EXPORT_UNFINISHED=0): $RUN is not finished"
    rm -rf "experiments/runs/$RUN/export"
  else
    run_stage export $PY -m wce_mjx.train --export "$RUN"
  fi
  cp "experiments/runs/$RUN/metrics.jsonl" "experiments/runs/$RUN/config.json" "$RES/"
  for f in summary.json segments.jsonl; do
    [ -f "experiments/runs/$RUN/$f" ] && cp "experiments/runs/$RUN/$f" "$RES/"
  done
  if [ -n "${OUT:-}" ]; then
    if [ "$train_rc" = 130 ]; then pack_run unfinished; else pack_run finished; fi
  fi
fi
if [ "$stage" = all ] || [ "$stage" = eval ]; then
  # shellcheck disable=SC2086
  run_stage evaluate $PY -m wce_mjx.evaluate --run "$RUN" --out "$RES" $EVAL_ARGS
  run_stage figures $PY -m wce_mjx.figures --run "$RUN" --out "$RES"  # before the ablation
  # shellcheck disable=SC2086
  run_stage ablate $PY -m wce_mjx.ablate --run "$RUN" --out "$RES" $EVAL_ARGS
  run_stage figures $PY -m wce_mjx.figures --run "$RUN" --out "$RES"  # now with Figs. 4, 5
  cp "experiments/runs/$RUN/metrics.jsonl" "experiments/runs/$RUN/config.json" "$RES/"
  case "$RES" in  # RES may already lie under $OUT (results come back even if cut short)
    "${OUT:-/nonexistent}"*) ;;
    *) if [ -n "${OUT:-}" ]; then tar -czf "$OUT/paper.tar.gz" "$RES"; fi ;;
  esac
fi
echo "done: $RES"
