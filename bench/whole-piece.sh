#!/usr/bin/env bash
# A 500-event piece live: the open benchmark phrase twenty times over, played on the local
# stack (the twin) over Zenoh with the schedule streamed in windows. Prints the schedule's head
# and largest window, the RSS of every node at the start, middle and end of the performance,
# the recording's growth per minute and the trial's Table-I row. On the exact twin
# (`--realism ideal`): what it measures is the stack's stamina, not a calibration.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/guqin-target}"
cargo build --quiet --workspace --bins
bin="$CARGO_TARGET_DIR/debug"
work=$(mktemp -d)
# KEEP=DIR keeps the run folder (metrics, WAV, session.mcap, the log) there.
trap 'kill $(jobs -p) 2>/dev/null || true; [ -n "${KEEP:-}" ] && mkdir -p "$KEEP" && cp -r "$work/run" "$work/perform.log" "$KEEP/"; rm -rf "$work"' EXIT
python3 - "$work/open-x20.toml" <<'PY'
import sys
text = open("scores/cang-hai-xiao-open.toml").read()
head, events = text.split("[[event]]", 1)
open(sys.argv[1], "w").write(head + ("[[event]]" + events.rstrip() + "\n\n") * 20)
PY
# Every line the run prints, stamped with the wall time it came.
"$bin/guqin" perform "$work/open-x20.toml" --realism ideal --trials 1 --out "$work/run" \
    2> >(while IFS= read -r line; do printf '%s %s\n' "$(date +%s.%N)" "$line"; done >"$work/perform.log") \
    >"$work/perform.out" &
pid=$!
# The RSS of the orchestrator and of every node it launched, once a second.
while kill -0 "$pid" 2>/dev/null; do
    now=$(date +%s.%N)
    { ps -o comm=,rss= -p "$pid"; ps -o comm=,rss= --ppid "$pid"; } 2>/dev/null | sed "s/^/$now /" >>"$work/rss.txt" || true
    sleep 1
done
wait "$pid" || { tail -30 "$work/perform.log"; exit 1; }
sleep 1
python3 - "$work" <<'PY'
import collections, json, os, re, sys
work = sys.argv[1]
log = [l.split(" ", 1) for l in open(f"{work}/perform.log").read().splitlines() if " " in l]
head = next(l for _, l in log if "acknowledged by" in l)
print(head.strip())
playing = [float(t) for t, l in log if re.search(r"\] event +\d+ of", l)]
start, end = playing[0], playing[-1]
print(f"performance: {end - start:.0f} s of progress lines")
reput = sum("put again" in l for _, l in log)
print(f"windows put again (not acknowledged within {0.25} s): {reput}")
rss = collections.defaultdict(list)
for line in open(f"{work}/rss.txt"):
    t, name, kb = line.split()
    rss[name].append((float(t), int(kb)))
def at(samples, t):
    return min(samples, key=lambda s: abs(s[0] - t))[1] / 1024
print(f"{'node':<14} {'start MB':>9} {'middle MB':>10} {'end MB':>8} {'middle->end':>12}")
growth = {}
for name, samples in sorted(rss.items()):
    a, m, e = (at(samples, t) for t in (start, (start + end) / 2, end))
    growth[name] = 100 * (e - m) / m
    print(f"{name:<14} {a:>9.1f} {m:>10.1f} {e:>8.1f} {growth[name]:>+11.1f}%")
mcap = os.path.getsize(f"{work}/run/session.mcap") / 1e6
wav = sum(os.path.getsize(f"{work}/run/{f}") for f in os.listdir(f"{work}/run") if f.endswith(".wav")) / 1e6
minutes = (end - start) / 60
print(f"recording: session.mcap {mcap:.1f} MB ({mcap / minutes:.1f} MB/min), WAV {wav:.1f} MB ({wav / minutes:.1f} MB/min)")
m = json.load(open(f"{work}/run/metrics.json"))["trials"][0]
print(f"trial: {m['correct']}/{m['events']} correct, missed {m['unmatched']}, wrong {m['wrong']}, extra {m['extra']}")
# Under `make soak` (GUQIN_SOAK=1) the run must hold: 99% of the events correct, every node's
# memory flat over the second half (at most 5% growth).
if os.environ.get("GUQIN_SOAK") == "1":
    grown = {n: g for n, g in growth.items() if g > 5.0}
    if 100 * m["correct"] < 99 * m["events"] or grown:
        sys.exit(f"whole piece: {m['correct']}/{m['events']} correct (at least 99% needed); grew more than 5%: {grown}")
    print("whole piece: held (at least 99% correct, every node's memory flat)")
PY
