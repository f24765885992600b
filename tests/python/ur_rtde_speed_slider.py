"""Sets a UR controller's speed slider with ur_rtde's RTDEIOInterface (PyPI `ur-rtde`), none of
the project's code, and reads it back with RTDEReceiveInterface; prints JSON: the speed scaling
before and after, and whether the set was taken."""

import json
import sys
import time

import rtde_io
import rtde_receive

host, fraction = sys.argv[1], float(sys.argv[2])
r = rtde_receive.RTDEReceiveInterface(host)
before = r.getSpeedScaling()
io = rtde_io.RTDEIOInterface(host)
taken = io.setSpeedSlider(fraction)
deadline = time.monotonic() + 2.0
while abs(r.getSpeedScaling() - fraction) > 1e-9 and time.monotonic() < deadline:
    time.sleep(0.01)
print(json.dumps({"before": before, "taken": taken, "after": r.getSpeedScaling()}))
io.disconnect()
r.disconnect()
