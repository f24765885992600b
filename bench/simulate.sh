#!/usr/bin/env bash
# Speed of a performance in simulated time (`guqin simulate`) against real time: every shipped
# score, then the H7 phrase repeated to a 500-event piece. The twin's arms stand where they are
# registered (--registration-mm 0) on the exact twin (--realism ideal), so that no harmonic is
# gated out for want of calibration.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/guqin-target}"
cargo build --quiet --workspace --bins  # the feature set `make build` builds: no second build
guqin="$CARGO_TARGET_DIR/debug/guqin"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# The H7 phrase's events twenty times over (the header once).
python3 - "$work/h7-x20.toml" <<'PY'
import sys
text = open("scores/cang-hai-xiao-h7.toml").read()
head, events = text.split("[[event]]", 1)
open(sys.argv[1], "w").write(head + ("[[event]]" + events.rstrip() + "\n\n") * 20)
PY
printf '%-28s %8s %12s %10s %8s\n' score correct simulated_s wall_s x_real
for score in scores/*.toml "$work/h7-x20.toml"; do
    out="$work/$(basename "$score" .toml)"
    "$guqin" simulate "$score" --realism ideal --auto-kappa --registration-mm 0 --out "$out" >"$out.log" 2>&1 || { cat "$out.log"; exit 1; }
    python3 - "$out" "$(basename "$score")" "$out.log" <<'PY'
import json, re, sys
m = json.load(open(sys.argv[1] + "/metrics.json"))["trials"][0]
speed = re.search(r"simulated ([\d.]+) s in ([\d.]+) s \(([\d.]+)x real time\)", open(sys.argv[3]).read())
print(f"{sys.argv[2]:<28} {m['correct']:>4}/{m['events']:<4} {speed[1]:>11} {speed[2]:>10} {speed[3]:>8}")
PY
done
