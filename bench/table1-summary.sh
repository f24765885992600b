#!/usr/bin/env bash
# The side-by-side table of bench/table1-seeds.sh: every run folder's trials scored again
# against its reference template with `guqin eval` (Table I and the level error), per seed,
# mode and calibration, then the totals.
#   bench/table1-summary.sh OUT SEEDS...
set -euo pipefail
out="$1"; shift
bin="${CARGO_TARGET_DIR:-$HOME/.cache/guqin-target}/debug"
for seed in "$@"; do
  for kind in nominal calibrated; do
    for mode in open h7; do
      dir="$out/seed-$seed-$kind/$mode"
      score="scores/cang-hai-xiao-$mode.toml"
      "$bin/guqin" eval --score "$score" --reference "$dir/reference.wav" --json "$dir"/trial-*.wav > "$dir/eval.json"
    done
  done
done
python3 - "$out" "$@" <<'PY'
import json, sys
out, seeds = sys.argv[1], sys.argv[2:]
print("| seed | mode | calibration | correct | M/W/E | full phrase | RMSE_t ms (max) | pitch MAE c (max) | level MAE dB (mean) |")
print("|---|---|---|---|---|---|---|---|---|")
tot = {}
for seed in seeds:
    for kind in ["nominal", "calibrated"]:
        for mode in ["open", "h7"]:
            tr = json.load(open(f"{out}/seed-{seed}-{kind}/{mode}/eval.json"))
            tr = tr["trials"] if isinstance(tr, dict) else tr
            c = sum(x["correct"] for x in tr); n = sum(x["events"] for x in tr)
            mwe = "/".join(str(sum(x[k] for x in tr)) for k in ["unmatched", "wrong", "extra"])
            full = sum(1 for x in tr if x["full_phrase_success"])
            pick = lambda k: [x[k] for x in tr if x.get(k) is not None]
            mx = lambda v: f"{max(v):.2f}" if v else "-"
            mean = lambda v: f"{sum(v) / len(v):.2f}" if v else "-"
            print(f"| {seed} | {mode} | {kind} | {c}/{n} | {mwe} | {full}/{len(tr)} | {mx(pick('rmse_t_ms'))} | {mx(pick('pitch_mae_cents'))} | {mean(pick('level_mae_db'))} |")
            a = tot.setdefault((mode, kind), [0, 0, 0, 0, []])
            a[0] += c; a[1] += n; a[2] += full; a[3] += len(tr); a[4] += pick("level_mae_db")
for (mode, kind), a in sorted(tot.items()):
    lv = f"{sum(a[4]) / len(a[4]):.2f}" if a[4] else "-"
    print(f"| all | {mode} | {kind} | {a[0]}/{a[1]} | | {a[2]}/{a[3]} | | | {lv} |")
PY
