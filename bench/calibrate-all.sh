#!/usr/bin/env bash
# A rig set up once for many pieces: on the twin of each seed, `guqin calibrate --all` (every
# finger of the right hand on every string, every string's contact of the left) into a fresh
# calibration store, then both benchmark phrases with `guqin perform` and no other flag (the
# stored calibration is found). Prints one line per seed: calibration time, pairs calibrated,
# and each phrase's correct events.
#   bench/calibrate-all.sh [SEEDS] [OUT] [REALISM]     defaults: "1 2 3", runs/calibrate-all, ideal
# (the figures in the book's Benchmarks were measured on the exact twin)
set -euo pipefail
seeds="${1:-1 2 3}"
out="${2:-runs/calibrate-all}"
realism="${3:-ideal}"
bin="${CARGO_TARGET_DIR:-$HOME/.cache/guqin-target}/debug"
mkdir -p "$out"
for seed in $seeds; do
  export GUQIN_STATE_DIR="$out/seed-$seed/state"
  rm -rf "$out/seed-$seed"
  mkdir -p "$out/seed-$seed"
  started=$(date +%s)
  "$bin/guqin" calibrate --all --realism "$realism" --seed "$seed" --out "$out/seed-$seed/calibration" \
    > "$out/seed-$seed/calibration.txt" 2> "$out/seed-$seed/calibration.log"
  took=$(( $(date +%s) - started ))
  plucks=$(grep -c '^\(thumb\|index\|middle\|ring\) ' "$out/seed-$seed/calibration.txt" || true)
  line="seed $seed: calibrate --all ${took} s, $plucks plucks"
  for phrase in cang-hai-xiao-open cang-hai-xiao-h7; do
    "$bin/guqin" perform "scores/$phrase.toml" --realism "$realism" --seed "$seed" --out "$out/seed-$seed/$phrase" \
      > "$out/seed-$seed/$phrase.txt" 2> "$out/seed-$seed/$phrase.log"
    correct=$(awk '$1 == "1" { print $2 "/" $2 + $3 + $4 }' "$out/seed-$seed/$phrase.txt")
    used=$(grep -m1 '^primitives:' "$out/seed-$seed/$phrase.log" | sed 's/ (calibrated.*current/ (current/')
    line="$line; $phrase $correct"
  done
  echo "$line ($used)"
done
