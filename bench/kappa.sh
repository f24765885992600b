#!/usr/bin/env bash
# The kappa (paper eq. 9: how much slower than written) the arms' limits cost: each benchmark
# phrase and the style set (`repertoire::synthetic::style_set`, with chords) planned as
# `guqin plan --auto-kappa` plans them, against the rig file given (default: rigs/default.toml).
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/guqin-target}"
rig="${1:-rigs/default.toml}"
cargo build --quiet --workspace --bins --examples
bin="$CARGO_TARGET_DIR/debug"
for s in scores/cang-hai-xiao-h7.toml scores/cang-hai-xiao-open.toml scores/left-hand.toml scores/techniques.toml; do
  printf '%-32s ' "$s"
  "$bin/guqin" plan --auto-kappa --json --rig-file "$rig" "$s" 2>/dev/null \
    | python3 -c 'import json, sys; print("kappa %.3f" % json.load(sys.stdin)["kappa"])' || echo "refused"
done
"$bin/examples/plan_style_phrases" --chords --rig-file "$rig" | tail -3
