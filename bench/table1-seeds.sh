#!/usr/bin/env bash
# Table I over several twin seeds (default perturbations): each seed's two benchmark phrases
# without calibration (the visual estimate only, one trial) and after `guqin calibrate` (TRIALS
# trials with the library fixed), then the side-by-side table (bench/table1-summary.sh).
#   bench/table1-seeds.sh [SEEDS] [TRIALS] [OUT]     defaults: "1 2 3 4 5", 5, runs/table1-seeds
set -euo pipefail
seeds="${1:-1 2 3 4 5}"
trials="${2:-5}"
out="${3:-runs/table1-seeds}"
bin="${CARGO_TARGET_DIR:-$HOME/.cache/guqin-target}/debug"
mkdir -p "$out"
for seed in $seeds; do
  "$bin/guqin" experiment table1 --seed "$seed" --trials 1 --out "$out/seed-$seed-nominal" > "$out/seed-$seed-nominal.md" 2> "$out/seed-$seed-nominal.log"
  "$bin/guqin" experiment table1 --seed "$seed" --trials "$trials" --calibrate --out "$out/seed-$seed-calibrated" > "$out/seed-$seed-calibrated.md" 2> "$out/seed-$seed-calibrated.log"
  echo "seed $seed done"
done
bench/table1-summary.sh "$out" $seeds
