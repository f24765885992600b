"""Times librosa (onset.onset_detect + pyin, fmin 50 Hz) on the same WAV files as our analysis
and scores both against the twin's truth with mir_eval. Called by bench/audio.sh."""

import json
import sys
import time

import librosa
import mir_eval
import numpy as np

PITCH_WINDOW = (0.015, 0.135)  # s after the onset: the window our analysis reads f0 from


def librosa_events(y, sr):
    onsets = librosa.onset.onset_detect(y=y, sr=sr, units="time", backtrack=False)
    f0, voiced, _ = librosa.pyin(y, fmin=50.0, fmax=800.0, sr=sr)
    times = librosa.times_like(f0, sr=sr)
    events = []
    for t in onsets:
        sel = (times >= t + PITCH_WINDOW[0]) & (times <= t + PITCH_WINDOW[1]) & voiced & ~np.isnan(f0)
        events.append({"t": float(t), "f0": float(np.median(f0[sel])) if sel.any() else None})
    return events


def score(truth, events):
    ref = np.array([p["t"] for p in truth])
    est = np.array([e["t"] for e in events])
    f, p, r = mir_eval.onset.f_measure(ref, est, window=0.05)
    pairs = mir_eval.util.match_events(ref, est, 0.05)
    cents = [abs(1200 * np.log2(events[j]["f0"] / truth[i]["f0"])) for i, j in pairs if events[j]["f0"]]
    within = sum(c <= 50 for c in cents) / len(truth)
    return {"f1": f, "pitch_within_50c": within, "median_cents": float(np.median(cents)) if cents else None}


def main():
    ours = {r["file"]: r for r in json.load(open(sys.argv[1]))}
    files = sys.argv[2:]
    y0, sr0 = librosa.load(files[0], sr=None)
    librosa_events(y0, sr0)  # warm-up: numba compiles here, not in the timing
    rows = []
    for wav in files:
        truth = json.load(open(wav.replace(".wav", ".truth.json")))
        y, sr = librosa.load(wav, sr=None)
        best = float("inf")
        for _ in range(3):
            start = time.perf_counter()
            events = librosa_events(y, sr)
            best = min(best, time.perf_counter() - start)
        mine = ours[wav]
        rows.append({
            "file": wav.split("/")[-1],
            "audio_s": len(y) / sr,
            "ours_ms": 1e3 * mine["seconds"],
            "librosa_ms": 1e3 * best,
            "speedup": best / mine["seconds"],
            "ours": score(truth, mine["events"]),
            "librosa": score(truth, events),
        })
    print(f"{'file':<28} {'audio s':>7} {'ours ms':>8} {'librosa ms':>10} {'speedup':>8}  "
          f"{'F1 ours/librosa':>16}  {'pitch<=50c ours/librosa':>24}  {'median c ours/librosa':>22}")
    for r in rows:
        o, l = r["ours"], r["librosa"]
        med = lambda x: "-" if x is None else f"{x:.2f}"
        print(f"{r['file']:<28} {r['audio_s']:>7.1f} {r['ours_ms']:>8.1f} {r['librosa_ms']:>10.0f} {r['speedup']:>7.0f}x  "
              f"{o['f1']:>7.3f}/{l['f1']:<8.3f}  {o['pitch_within_50c']:>11.3f}/{l['pitch_within_50c']:<12.3f}  "
              f"{med(o['median_cents']):>10}/{med(l['median_cents']):<11}")
    json.dump(rows, open(sys.argv[1].replace(".json", "-table.json"), "w"), indent=1)


if __name__ == "__main__":
    main()
