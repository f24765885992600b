#!/usr/bin/env bash
# Our audio analysis against librosa (onset_detect + pyin) on the same twin recordings, in one
# run: time per file (ours: best of 20; librosa: best of 3 after a warm-up, so numba's
# compilation is not counted) and onset F1 / pitch accuracy of both against the twin's truth
# (mir_eval). librosa and mir_eval go into a virtual environment under ~/.cache.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/guqin-target}"
venv="$HOME/.cache/guqin-bench-venv"
if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c "import librosa, mir_eval" 2>/dev/null; then
  echo "installing librosa and mir_eval into $venv"
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q "librosa==0.11.0" "mir_eval==0.8.2"
fi
cargo build -q --workspace --bins --examples
bin="$CARGO_TARGET_DIR/debug"
out="$(mktemp -d)"
files=()
for phrase in open h7; do
  for seed in 1 2 3; do
    wav="$out/cang-hai-xiao-$phrase-seed$seed.wav"
    "$bin/sim-world" render "scores/cang-hai-xiao-$phrase.toml" --seed "$seed" --out "$wav" --truth "${wav%.wav}.truth.json" >/dev/null
    files+=("$wav")
  done
done

: > "$out/ours.json"
ours_open=$("$bin/examples/analyse" --score scores/cang-hai-xiao-open.toml --repeat 20 "${files[@]:0:3}")
ours_h7=$("$bin/examples/analyse" --score scores/cang-hai-xiao-h7.toml --repeat 20 "${files[@]:3:3}")
python3 -c "import json,sys; print(json.dumps(json.loads(sys.argv[1]) + json.loads(sys.argv[2])))" "$ours_open" "$ours_h7" > "$out/ours.json"
"$venv/bin/python" bench/audio_vs_librosa.py "$out/ours.json" "${files[@]}"
echo "(recordings and tables in $out)"
