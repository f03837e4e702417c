#!/usr/bin/env bash
# The soak test: a 10 Hz stream of 50 people entering and leaving, for MINUTES minutes (default
# 60), through `sgm-predict` (a pipe) and through the Python package's `sgm.Predictor`, side by
# side (scripts/soak.py is one side). Each prints a markdown row per minute: frames, people
# tracked, resident memory, and the p50 / p99 / max latency of that minute's frames; then a
# verdict per side: RSS flat within 5 % (minute 2 on, after the allocator's warm-up) and p99 at
# most 2 x p50 in every minute.
#
#   scripts/soak.sh                       # 60 minutes, models/zara1
#   MINUTES=2 scripts/soak.sh             # a quick look
#   MODEL=models/hotel scripts/soak.sh
#   NO_BUILD=1 CARGO_TARGET_DIR=... PYTHON=venv/bin/python scripts/soak.sh
#
# PYTHON is an interpreter with the `sgm` package installed (`pip install crates/sgm-py`); without
# it the script builds the release wheel into a fresh venv under $SOAK_DIR (default
# target/soak). Both sides run at once on the same machine, so each also shares the CPU with the
# other: name the CPU and what else ran with the table.
set -euo pipefail
cd "$(dirname "$0")/.."

minutes="${MINUTES:-60}"
model="${MODEL:-models/zara1}"
target="${CARGO_TARGET_DIR:-target}"
soak="${SOAK_DIR:-$target/soak}"
mkdir -p "$soak"
if [[ -z "${NO_BUILD:-}" ]]; then cargo build --release --locked --workspace; fi
python="${PYTHON:-}"
if [[ -z "$python" ]]; then
    python3 -m venv "$soak/venv"
    "$soak/venv/bin/pip" install -q maturin numpy
    "$soak/venv/bin/maturin" build --release --locked -m crates/sgm-py/Cargo.toml -o "$soak/wheels" \
        -i "$soak/venv/bin/python"
    "$soak/venv/bin/pip" install -q --force-reinstall "$soak"/wheels/sgm-*.whl
    python="$soak/venv/bin/python"
fi

echo "soak: $minutes min, $model, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(nproc) cores"
python3 scripts/soak.py --mode cli --bin "$target/release/sgm-predict" --model "$model" \
    --minutes "$minutes" > "$soak/cli.md" &
cli=$!
"$python" scripts/soak.py --mode python --model "$model" --minutes "$minutes" > "$soak/python.md" &
py=$!
wait "$cli" "$py"

for side in cli python; do
    echo
    cat "$soak/$side.md"
    python3 - "$soak/$side.md" <<'EOF'
import sys
rows = [l.strip("|\n").split("|") for l in open(sys.argv[1]) if l.startswith("| ") and l[2].isdigit()]
rss = [float(r[3]) for r in rows]
steady = rss[1:] or rss
spread = (max(steady) - min(steady)) / min(steady)
ratios = [float(r[5]) / float(r[4]) for r in rows]
print(f"\nRSS from minute 2 on: {min(steady):.1f}-{max(steady):.1f} MB, spread {100 * spread:.1f} % "
      f"({'flat' if spread <= 0.05 else 'NOT flat'} within 5 %); p99 / p50 per minute: "
      f"{min(ratios):.2f}-{max(ratios):.2f} ({'within' if max(ratios) <= 2 else 'NOT within'} 2x)")
EOF
done
