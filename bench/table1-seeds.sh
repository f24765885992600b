#!/usr/bin/env bash
# Table I over several twin seeds (default perturbations): each seed's two benchmark phrases
# without calibration (the visual estimate only, one trial) and after `guqin calibrate` (TRIALS
# trials with the library fixed), then the side-by-side table (bench/table1-summary.sh).
# A run that fails (a node aborting the run, say) is tried once more from the start, its log
# kept as RUN.log.1; both attempts are reported.
#   bench/table1-seeds.sh [SEEDS] [TRIALS] [OUT] [REALISM]     defaults: "1 2 3 4 5", 5,
#   runs/table1-seeds, ideal (the figures in the book were measured on the exact twin)
set -euo pipefail
seeds="${1:-1 2 3 4 5}"
trials="${2:-5}"
out="${3:-runs/table1-seeds}"
realism="${4:-ideal}"
bin="${CARGO_TARGET_DIR:-$HOME/.cache/guqin-target}/debug"
mkdir -p "$out"
# A calibration store of the bench's own: nothing stored elsewhere changes what it measures.
export GUQIN_STATE_DIR="$out/state"
# run NAME ARGS...: guqin experiment table1 into OUT/NAME, a second time if the first fails.
run() {
  local name="$1"; shift
  for attempt in 1 2; do
    if "$bin/guqin" experiment table1 --realism "$realism" "$@" --out "$out/$name" > "$out/$name.md" 2> "$out/$name.log"; then return; fi
    [ "$attempt" = 2 ] && return 1
    echo "$name failed: $(grep -m1 '^error' "$out/$name.log" || true); running it again" >&2
    mv "$out/$name.log" "$out/$name.log.1"
    rm -rf "${out:?}/$name"
  done
}
for seed in $seeds; do
  run "seed-$seed-nominal" --seed "$seed" --trials 1 --nominal
  run "seed-$seed-calibrated" --seed "$seed" --trials "$trials" --calibrate
  echo "seed $seed done"
done
bench/table1-summary.sh "$out" $seeds
