#!/usr/bin/env bash
# Benchmark of the digital twin: synthesis speed (goal: above 20x real time on one core) and
# camera render time per frame. Same build profile as the tests.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/guqin-target}"
cargo run --quiet --example twin_bench -p sim
