#!/usr/bin/env bash
# Table I over several twin seeds (default perturbations): each seed's two benchmark phrases
# without calibration (the visual estimate only) and after `guqin calibrate`, side by side.
#   bench/table1-seeds.sh [SEEDS] [TRIALS] [OUT]     defaults: "1 2 3 4 5", 5, runs/table1-seeds
set -euo pipefail
seeds="${1:-1 2 3 4 5}"
trials="${2:-5}"
out="${3:-runs/table1-seeds}"
bin="${CARGO_TARGET_DIR:-$HOME/.cache/guqin-target}/debug"
mkdir -p "$out"
for seed in $seeds; do
  "$bin/guqin" experiment table1 --seed "$seed" --trials 1 --out "$out/seed-$seed-nominal" > "$out/seed-$seed-nominal.md" 2> "$out/seed-$seed-nominal.log"
  "$bin/guqin" experiment table1 --seed "$seed" --trials "$trials" --calibrate --out "$out/seed-$seed-calibrated" > "$out/seed-$seed-calibrated.md" 2> "$out/seed-$seed-calibrated.log"
  echo "seed $seed done"
done
python3 - "$out" $seeds <<'PY'
import json, sys
out, seeds = sys.argv[1], sys.argv[2:]
print("| seed | mode | calibration | correct | M/W/E | full phrase | RMSE_t ms | pitch MAE c |")
print("|---|---|---|---|---|---|---|---|")
tot = {}
for seed in seeds:
    for kind in ["nominal", "calibrated"]:
        t = json.load(open(f"{out}/seed-{seed}-{kind}/table1.json"))
        for m in t["modes"]:
            tr = m["trials"]
            c = sum(x["correct"] for x in tr); n = sum(x["events"] for x in tr)
            mwe = "/".join(str(sum(x[k] for x in tr)) for k in ["unmatched", "wrong", "extra"])
            full = sum(1 for x in tr if x["full_phrase_success"])
            rm = [x["rmse_t_ms"] for x in tr if x["rmse_t_ms"] is not None]
            pm = [x["pitch_mae_cents"] for x in tr if x["pitch_mae_cents"] is not None]
            f = lambda v: f"{max(v):.2f}" if v else "-"
            print(f"| {seed} | {m['mode']} | {kind} | {c}/{n} | {mwe} | {full}/{len(tr)} | max {f(rm)} | max {f(pm)} |")
            k = (m["mode"], kind); a = tot.setdefault(k, [0, 0, 0, 0])
            a[0] += c; a[1] += n; a[2] += full; a[3] += len(tr)
for (mode, kind), a in sorted(tot.items()):
    print(f"| all | {mode} | {kind} | {a[0]}/{a[1]} | | {a[2]}/{a[3]} | | |")
PY
