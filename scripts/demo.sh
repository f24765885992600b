#!/usr/bin/env bash
# Plays the open-string benchmark phrase in the digital twin and says where the report is.
set -euo pipefail
bin="$1"
out="runs/demo-$(date +%Y%m%d-%H%M%S)"
echo "demo: guqin perform scores/cang-hai-xiao-open.toml --out $out"
"$bin/guqin" perform scores/cang-hai-xiao-open.toml --out "$out"
echo "demo: the run folder is $out (metrics.json, report.html, geometry.json, vision-overlay.png, trial-1.wav, trial-1-events.json, schedule.json, session.mcap, logs/)"
