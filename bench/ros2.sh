#!/bin/sh
# The tactile gate's latency with the ROS 2 bridge on (guqin perform --ros2, every arm state,
# link frame, log line and event to a ROS 2 router on loopback) against off: runs of the H7
# phrase in turn on the twin (2 trials each).
set -e
cd "$(dirname "$0")/.."
cargo build --workspace --bins
cargo test -p system-tests --test system -- --ignored --nocapture ros2::the_ros2_bridge_on_against_off 2>&1 | grep -E "bridge|test result"
