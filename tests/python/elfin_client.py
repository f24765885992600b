"""A plain socket client of Han's Elfin command protocol, written from the protocol's public
description (TCP 10003, `Name,p1,...,;` answered `Name,OK,...,;` or `Name,Fail,code,;`, one
request at a time), none of the project's code. Brings the arm up, reads ReadActPos and
ReadRobotState, streams a 1 s motion of joint 1 by StartServo + PushServoJ every 10 ms, reads
the joints again; prints what it saw as JSON."""

import json
import socket
import sys
import time

host, port = sys.argv[1], int(sys.argv[2])
s = socket.create_connection((host, port), timeout=3)
s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
buf = b""


def ask(*fields):
    global buf
    s.sendall((",".join(str(f) for f in fields) + ",;").encode())
    while b";" not in buf:
        chunk = s.recv(4096)
        if not chunk:
            raise SystemExit("the controller closed the connection")
        buf += chunk
    msg, buf = buf.split(b";", 1)
    parts = msg.decode().rstrip(",").split(",")
    if parts[0] != fields[0] or parts[1] != "OK":
        raise SystemExit(f"{fields[0]} answered {msg!r}")
    return parts[2:]


ask("Electrify")
ask("StartMaster")
ask("GrpEnable", 0)
until = time.monotonic() + 5
while ask("ReadCurFSM", 0)[0] != "33":
    if time.monotonic() > until:
        raise SystemExit("not ready")
    time.sleep(0.02)
pos = [float(x) for x in ask("ReadActPos", 0)]
state = ask("ReadRobotState", 0)
start = pos[:6]
ask("StartServo", 0, 0.01, 0.05)
pushed = 0
t0 = time.monotonic()
while True:
    t = time.monotonic() - t0
    if t > 1.0:
        break
    q = list(start)
    q[0] = start[0] + 5.0 * t  # degrees: 5 deg/s on joint 1
    ask("PushServoJ", 0, *[f"{x:.6f}" for x in q])
    pushed += 1
    time.sleep(max(0.0, (pushed * 0.01) - (time.monotonic() - t0)))
time.sleep(0.3)
end = [float(x) for x in ask("ReadActPos", 0)][:6]
print(json.dumps({
    "act_pos_fields": len(pos),
    "robot_state_fields": len(state),
    "start_deg": start,
    "end_deg": end,
    "pushed": pushed,
    "target_deg": start[0] + 5.0,
}))
