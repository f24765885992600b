"""A ROS 2 machine's view of `guqin perform --ros2`, with PyPI packages only: eclipse-zenoh plays
the ROS 2 router (rmw_zenohd) the bridge joins and the subscribers on it, and rosbags stands in
for ROS 2's type support (type hashes, CDR). It also joins the rig's own bus, to compare the
joints with the twin's measurements.

    ros2_client.py ROUTER HUB DISTRO NAMESPACE DOMAIN KEYS_JSON

ROUTER: the endpoint to listen on as the router; HUB: the stack's endpoint; KEYS_JSON: the
rig's keys for each side (`meas`, `state`). Prints `ready` once the router listens, collects
until a line on stdin, then checks and prints one JSON object; exits 1 with the reasons when a
check fails.
"""

import json
import os
import re
import struct
import sys
import threading
import time
import xml.etree.ElementTree as ET

import xxhash
import zenoh
from rosbags.typesys import Stores, get_typestore

ROUTER, HUB, DISTRO, NAMESPACE, DOMAIN, KEYS = sys.argv[1:7]
KEYS = json.loads(KEYS)
JAZZY = get_typestore(Stores.ROS2_JAZZY)
STORE = JAZZY if DISTRO == "jazzy" else get_typestore(Stores.ROS2_HUMBLE)
NS = "/" + NAMESPACE.strip("/") if NAMESPACE.strip("/") else "/"
TOPICS = {
    "joint_states": "sensor_msgs/msg/JointState",
    "tf": "tf2_msgs/msg/TFMessage",
    "tf_static": "tf2_msgs/msg/TFMessage",
    "robot_description": "std_msgs/msg/String",
    "rosout": "rcl_interfaces/msg/Log",
    "events": "std_msgs/msg/String",
}
LATCHED = ("tf_static", "robot_description")
failures = []
lock = threading.Lock()


def check(ok, what):
    if not ok:
        failures.append(what)
    return ok


def fq(topic):
    return f"{NS}/{topic}" if NS != "/" else f"/{topic}"


def demangle(dds):
    m = re.fullmatch(r"(\w+)::msg::dds_::(\w+)_", dds)
    return f"{m.group(1)}/msg/{m.group(2)}" if m else None


def expected_hash(ros_type):
    return JAZZY.hash_rihs01(ros_type) if DISTRO == "jazzy" else "TypeHashNotSupported"


QOS = re.compile(r"(\d?):(\d?):(\d?),(\d*):(\d*),(\d*):(\d*),(\d*):(\d?),(\d*),(\d*)")


def parse_token(key):
    """A liveliness token as rmw_zenoh's graph cache parses it (liveliness_utils.cpp)."""
    parts = key.split("/")
    if parts[0] != "@ros2_lv" or any(p == "" for p in parts):
        return None
    if len(parts) < 9:
        return None
    t = {
        "domain": parts[1],
        "zid": parts[2],
        "node_id": parts[3],
        "entity_id": parts[4],
        "kind": parts[5],
        "enclave": parts[6].replace("%", "/"),
        "namespace": parts[7].replace("%", "/"),
        "node": parts[8],
    }
    if t["kind"] == "NN":
        return t if len(parts) == 9 else None
    if t["kind"] not in ("MP", "MS", "SS", "SC") or len(parts) != 13:
        return None
    qos = QOS.fullmatch(parts[12])
    if qos is None:
        return None
    t.update(topic=parts[9].replace("%", "/"), type=parts[10], hash=parts[11], qos=qos.groups(), token=key)
    return t


tokens = {}
samples = {}  # data key -> [(payload, attachment, arrival)]
truth = {"left": [], "right": [], "exact_left": set(), "exact_right": set(), "state_left": 0, "state_right": 0}


def on_token(s):
    with lock:
        if s.kind == zenoh.SampleKind.PUT:
            tokens[str(s.key_expr)] = parse_token(str(s.key_expr))


def on_data(s):
    att = s.attachment.to_bytes() if s.attachment is not None else None
    with lock:
        samples.setdefault(str(s.key_expr), []).append((s.payload.to_bytes(), att, time.time()))


def on_bus(s):
    key = str(s.key_expr)
    msg = json.loads(s.payload.to_bytes())
    with lock:
        for side in ("left", "right"):
            if key == KEYS[side]["meas"]:
                truth[side].append(tuple(msg["q"]))
                truth["exact_" + side].add(tuple(msg["q"]))
            elif key == KEYS[side]["state"]:
                truth["state_" + side] += 1


def config(mode, listen=None, connect=None):
    c = {"mode": mode, "scouting": {"multicast": {"enabled": False}}, "timestamping": {"enabled": True}}
    if listen:
        c["listen"] = {"endpoints": [listen]}
    if connect:
        c["connect"] = {"endpoints": [connect]}
    return zenoh.Config.from_json5(json.dumps(c))


router = zenoh.open(config("router", listen=ROUTER))
live = router.liveliness().declare_subscriber(f"@ros2_lv/{DOMAIN}/**", on_token, history=True)
data = router.declare_subscriber(f"{DOMAIN}/**", on_data)
print("ready", flush=True)

# The rig's bus, once the stack's hub is up (a peer retries its connection).
bus_config = config("peer", connect=HUB)
bus_config.insert_json5("connect/timeout_ms", "-1")
bus_config.insert_json5("connect/exit_on_failure", "false")
bus = zenoh.open(bus_config)
bus_subs = [bus.declare_subscriber(KEYS[s][k], on_bus) for s in ("left", "right") for k in ("meas", "state")]

# Joint states checked as they come: each against the twin's latest measurements.
joint_errors = []


def data_key(topic):
    with lock:
        for t in tokens.values():
            if t and t["kind"] == "MP" and t["topic"] == fq(topic):
                return f"{DOMAIN}/{t['topic'].strip('/')}/{t['type']}/{t['hash']}"
    return None


late = {}


def late_joiner():
    """A client that joins once the latched topics were published, through the router, as a
    transient-local rmw_zenoh subscriber does (an AdvancedSubscriber asking for history)."""
    while not all(data_key(t) for t in LATCHED) or not all(samples.get(data_key(t)) for t in LATCHED):
        time.sleep(0.2)
    time.sleep(1.0)
    s = zenoh.open(config("client", connect=ROUTER))
    got = {t: [] for t in LATCHED}
    history = zenoh.ext.HistoryConfig(detect_late_publishers=True)
    subs = [
        zenoh.ext.declare_advanced_subscriber(
            s,
            data_key(t),
            lambda smp, t=t: got[t].append((smp.payload.to_bytes(), smp.attachment.to_bytes() if smp.attachment else None)),
            history=history,
        )
        for t in LATCHED
    ]
    deadline = time.time() + 10
    while time.time() < deadline and not all(got.values()):
        time.sleep(0.1)
    late.update(got)
    for sub in subs:
        sub.undeclare()
    s.close()


joiner = threading.Thread(target=late_joiner, daemon=True)
joiner.start()
sys.stdin.readline()
print("collected; checking", file=sys.stderr, flush=True)
joiner.join(timeout=15)
live.undeclare()
data.undeclare()

def checked():
    """Every check of what was collected; the report."""
    report = {"distro": DISTRO}
    with lock:
        all_tokens = dict(tokens)
        all_samples = {k: list(v) for k, v in samples.items()}

    # The graph: the node's token and one publisher token per topic, parsed as rmw_zenoh does.
    parsed = [t for t in all_tokens.values() if t]
    check(len(parsed) == len(all_tokens), f"tokens rmw_zenoh would not parse: {[k for k, t in all_tokens.items() if not t]}")
    nodes = [t for t in parsed if t["kind"] == "NN" and t["node"] == "guqin"]
    check(len(nodes) == 1 and nodes[0]["namespace"] == NS and nodes[0]["enclave"] == "/", f"the node's token: {nodes}")
    pubs = {t["topic"]: t for t in parsed if t["kind"] == "MP" and t["node"] == "guqin"}
    report["graph"] = sorted(pubs)
    for topic, ros_type in TOPICS.items():
        t = pubs.get(fq(topic))
        if not check(t is not None, f"no publisher token for {fq(topic)}"):
            continue
        check(demangle(t["type"]) == ros_type, f"{topic}: type {t['type']}")
        check(t["hash"] == expected_hash(ros_type), f"{topic}: token hash {t['hash']}")
        check(t["namespace"] == NS and t["domain"] == DOMAIN and t["node_id"] == nodes[0]["node_id"], f"{topic}: {t}")
        durability = t["qos"][1]
        check(durability == ("1" if topic in LATCHED else ""), f"{topic}: durability {durability!r}")

    # Every sample: its key, attachment and payload.
    decoded = {}
    for key, got in all_samples.items():
        parts = key.split("/")
        topic, dds, hash_ = "/" + "/".join(parts[1:-2]), parts[-2], parts[-1]
        ros_type = demangle(dds)
        if not check(ros_type is not None and parts[0] == DOMAIN, f"a data key of no ROS type: {key}"):
            continue
        check(hash_ == expected_hash(ros_type), f"{key}: hash {hash_}, rosbags computes {expected_hash(ros_type)}")
        token = pubs.get(topic)
        gid = xxhash.xxh3_128_intdigest(token["token"].encode()).to_bytes(16, "little") if token else None
        sequence = []
        for payload, att, _ in got:
            if not check(att is not None and len(att) == 33, f"{key}: attachment {att!r}"):
                break
            seq, stamp_ns, length, sample_gid = struct.unpack("<qqB16s", att)
            check(length == 16 and sample_gid == gid, f"{key}: GID {sample_gid.hex()} against the token's {gid and gid.hex()}")
            check(abs(stamp_ns / 1e9 - time.time()) < 600, f"{key}: source time {stamp_ns}")
            sequence.append(seq)
            try:
                decoded.setdefault(topic, []).append(STORE.deserialize_cdr(payload, ros_type))
            except Exception as e:  # noqa: BLE001 - any failure to decode is the finding
                check(False, f"{key}: rosbags cannot decode a payload: {e}")
                break
        check(sequence == list(range(1, len(sequence) + 1)), f"{key}: sequence numbers {sequence[:5]}…")
    report["samples"] = {t: len(v) for t, v in decoded.items()}

    # The robot and its joint names.
    robots = decoded.get(fq("robot_description"), [])
    joint_names = {}
    links = set()
    if check(robots, "no /robot_description"):
        urdf = ET.fromstring(robots[-1].data)
        for j in urdf.iter("joint"):
            if j.get("type") == "revolute":
                joint_names.setdefault(j.get("name").split("_")[0], []).append(j.get("name"))
        links = {link.get("name") for link in urdf.iter("link")}

    # Joint states: both arms, the URDF's names, each equal to a twin measurement of that arm.
    per_side = {"left": [], "right": []}
    worst = 0.0
    for js in decoded.get(fq("joint_states"), []):
        side = js.name[0].split("_")[0] if len(js.name) else None
        if not check(side in per_side and list(js.name) == joint_names.get(side), f"joint names {list(js.name)}"):
            break
        per_side[side].append(js)
    report["joint_states"] = {s: len(v) for s, v in per_side.items()}
    report["arm_states"] = {s: truth["state_" + s] for s in per_side}
    for side, states in per_side.items():
        check(len(states) > 100, f"{side}: only {len(states)} joint states")
        # One joint state per arm state: the arms' rate (a few may fall before or after a window).
        check(abs(len(states) - truth["state_" + side]) <= 3, f"{side}: {len(states)} joint states, {truth['state_' + side]} arm states")
        stamps = [s.header.stamp.sec + s.header.stamp.nanosec * 1e-9 for s in states]
        if len(stamps) > 10:
            steps = sorted(b - a for a, b in zip(stamps, stamps[1:]))
            report.setdefault("rate_hz", {})[side] = round(1.0 / steps[len(steps) // 2], 2)
    searched = 0
    for side, states in per_side.items():
        # Each state's joints must be one of the twin's measurements of that arm: the same numbers
        # (found at once), or within 1e-6 rad of one (searched, a few at most).
        for js in states:
            if tuple(js.position) in truth["exact_" + side]:
                continue
            searched += 1
            if searched > 20:
                worst = float("inf")
                break
            err = min((max(abs(a - b) for a, b in zip(js.position, q)) for q in truth[side]), default=float("inf"))
            worst = max(worst, err)
    report["not_bitwise_equal"] = searched
    report["max_joint_error_rad"] = worst
    check(worst <= 1e-6, f"joint states {worst} rad from the twin's measurements")

    # TF: every frame a link of the URDF; the bases and the guqin on /tf_static.
    for tf in decoded.get(fq("tf"), [])[:200]:
        for t in tf.transforms:
            check(t.child_frame_id in links and t.header.frame_id in links, f"/tf frame {t.header.frame_id}->{t.child_frame_id}")
    statics = decoded.get(fq("tf_static"), [])
    if check(statics, "no /tf_static"):
        frames = {(t.header.frame_id, t.child_frame_id) for t in statics[-1].transforms}
        report["tf_static"] = sorted(f"{a}->{b}" for a, b in frames)
        check({("world", "right_base"), ("world", "left_base"), ("world", "guqin")} <= frames, f"/tf_static {frames}")

    # The log and the events.
    lines = [m.msg for m in decoded.get(fq("rosout"), [])]
    report["rosout"] = len(lines)
    check(any("all nodes up" in line for line in lines), f"/rosout: {lines[:5]}")
    kinds = {}
    for e in decoded.get(fq("events"), []):
        k = json.loads(e.data)["kind"]
        kinds[k] = kinds.get(k, 0) + 1
    report["events"] = kinds

    # The late joiner.
    report["late_joiner"] = {t: len(v) for t, v in late.items()}
    for t in LATCHED:
        got = late.get(t, [])
        if check(got, f"a late joiner got no {fq(t)}"):
            payload, att = got[-1]
            check(att is not None and len(att) == 33, f"late {t}: attachment")
            STORE.deserialize_cdr(payload, TOPICS[t])

    print("checked", file=sys.stderr, flush=True)
    report["failures"] = failures
    return report


# Zenoh's threads would keep a failed interpreter alive: every ending is an explicit exit.
try:
    result = checked()
    print(json.dumps(result), flush=True)
    code = 1 if failures else 0
except Exception:  # noqa: BLE001 - a crash of the checks is reported as one
    import traceback

    traceback.print_exc()
    code = 2
bus.close()
router.close()
sys.stderr.flush()
os._exit(code)
