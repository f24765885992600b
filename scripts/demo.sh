#!/usr/bin/env bash
# Plays the open-string benchmark phrase in the digital twin, a lab's twin (`--realism lab`, the
# default): its right hand calibrated by listening first, in simulated time, as a rig's would
# be; then says where the report is.
set -euo pipefail
bin="$1"
out="runs/demo-$(date +%Y%m%d-%H%M%S)"
mkdir -p "$out"
echo "demo: guqin calibrate scores/cang-hai-xiao-open.toml --simulate --out $out/calibration"
if ! "$bin/guqin" calibrate scores/cang-hai-xiao-open.toml --simulate --out "$out/calibration" \
    > "$out/calibration.txt" 2> "$out/calibration.log"; then
  tail -n 20 "$out/calibration.log"
  exit 1
fi
grep -E '^(command-to-motion|stored)' "$out/calibration.log" "$out/calibration.txt" -h || true
echo "demo: guqin perform scores/cang-hai-xiao-open.toml --out $out"
"$bin/guqin" perform scores/cang-hai-xiao-open.toml --out "$out"
echo "demo: the run folder is $out (metrics.json, report.html, geometry.json, vision-overlay.png, trial-1.wav, trial-1-events.json, schedule.json, session.mcap, logs/; calibration/ and calibration.log)"
