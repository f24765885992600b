"""Reads a UR controller with ur_rtde's RTDEReceiveInterface (PyPI `ur-rtde`), none of the
project's code: getTimestamp() and getActualQ() polled for SECONDS; prints what it saw as JSON
(the distinct packages, their rate, the largest difference of actual_q from EXPECTED, the modes
and the speed scaling)."""

import json
import sys
import time

import rtde_receive

host, seconds = sys.argv[1], float(sys.argv[2])
expected = [float(x) for x in sys.argv[3].split(",")]
r = rtde_receive.RTDEReceiveInterface(host)
stamps, worst = set(), 0.0
start = time.monotonic()
while time.monotonic() - start < seconds:
    stamps.add(r.getTimestamp())
    q = r.getActualQ()
    worst = max(worst, max(abs(a - b) for a, b in zip(q, expected)))
    time.sleep(0.0002)
ordered = sorted(stamps)
span = ordered[-1] - ordered[0]
print(json.dumps({
    "packages": len(ordered),
    "rate_hz": (len(ordered) - 1) / span if span > 0 else 0.0,
    "max_q_error_rad": worst,
    "robot_mode": r.getRobotMode(),
    "safety_mode": r.getSafetyMode(),
    "speed_scaling": r.getSpeedScaling(),
    "target_speed_fraction": r.getTargetSpeedFraction(),
}))
r.disconnect()
