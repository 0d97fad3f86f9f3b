#!/usr/bin/env bash
# One device call (H100/H200 through the device tool): install the carried wheels (.whl, from
# ../shared/tools/gpu-wheels), then run the benchmarks, each writing its JSON to $OUT as it
# finishes (a machine taken back mid-run still returns what was done).
#   usage on the device: WCE_COMMIT=<sha> bash experiments/gpu_bench.sh [world camera search train]
# then copy $OUT/*.json into experiments/results/bench/ and run `python -m wce_mjx.lab.bench --markdown`.
set -u
OUT=${OUT:-experiments/results/bench}
mkdir -p "$OUT"
source "$(dirname "$0")/lib.sh"  # carried wheels, PY, stamp
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$OUT/gpu.txt" 2>&1
python3 -m wce_mjx.lab.bench --out "$OUT" "$@" 2>&1 | grep --line-buffered -v "Failed to import" | tee "$OUT/bench.log"
