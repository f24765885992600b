#!/bin/sh
# The tactile gate's latency with a Foxglove viewer that subscribes to every channel and never
# reads, against no viewer: runs of the H7 phrase in turn on the twin (2 trials each).
set -e
cd "$(dirname "$0")/.."
cargo build --workspace --bins
cargo test -p system-tests --test system -- --ignored --nocapture stack::a_stalled_foxglove_viewer_against_none 2>&1 | grep -E "viewer|test result"
