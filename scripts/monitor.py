#!/usr/bin/env python3
"""Watch a performance from Python with the eclipse-zenoh client: prints key, size and the
decoded JSON of every message under a rig's key space (binary frames: their JSON header).
The key-expressions are defined in the Rust core; `guqin keys` prints them.

    pip install eclipse-zenoh==1.10.2
    python3 scripts/monitor.py --connect tcp/127.0.0.1:7447 --key "$(guqin keys --all)" [--seconds 10]
"""
import argparse
import json
import struct
import time

import zenoh


def describe(payload: bytes) -> str:
    if payload[:4] == b"GQB1":
        (n,) = struct.unpack("<I", payload[4:8])
        return f"{payload[8:8 + n].decode()} + {len(payload) - 8 - n} bytes"
    try:
        return json.dumps(json.loads(payload))[:400]
    except ValueError:
        return f"(undecodable, {len(payload)} bytes)"


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--connect", required=True)
    p.add_argument("--key", required=True, help="key-expression to watch, e.g. the output of `guqin keys --all`")
    p.add_argument("--seconds", type=float, default=None)
    p.add_argument("--skip", action="append", default=[], help="leave out keys starting with this")
    a = p.parse_args()
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([a.connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    prefix = a.key.rstrip("*")

    def show(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)[len(prefix):]
        if any(key.startswith(s) for s in a.skip):
            return
        data = sample.payload.to_bytes()
        print(f"{key} [{len(data)} B] {describe(data)}", flush=True)

    with zenoh.open(conf) as session:
        session.declare_subscriber(a.key, show)
        # A late joiner: the current schedule, if a performance holds one.
        for reply in session.get(prefix + "schedule", timeout=0.5):
            if reply.ok is not None:
                show(reply.ok)
        end = time.time() + a.seconds if a.seconds else None
        while end is None or time.time() < end:
            time.sleep(0.1)


if __name__ == "__main__":
    main()
