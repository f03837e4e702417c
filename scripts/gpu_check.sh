#!/usr/bin/env bash
# One GPU check, sized to finish within 10 minutes: the CubeCL tests (the fused scan's kernels,
# the block on the GPU, the whole model against ndarray) on each GPU backend, the latency table
# at N = 10, 50, 100, 200 for the paper and sgm presets on each backend beside the CPU default,
# and one short training run on the GPU; then one table of what passed and what it measured.
#
#   scripts/gpu_check.sh                         # build here (cargo), then run on wgpu
#   GPU_CHECK_BACKENDS="wgpu cuda" scripts/gpu_check.sh  # and on CUDA (its build downloads LLVM)
#   scripts/gpu_check.sh --pack DIR              # build, copy the executables to DIR, stop
#   scripts/gpu_check.sh --prebuilt DIR          # run executables packed earlier (no cargo)
#
# --pack and --prebuilt are for a GPU machine without a Rust toolchain: pack on an x86-64 box
# with the same features, carry DIR (a few tens of MB) over, run there. The release profile
# builds everything, so the tests, the bench and the trainer share one Burn build.
#
# The cuda feature's build downloads an LLVM bundle (tracel-llvm-bundler, for CubeCL's CUDA
# runtime): it fails on a machine without a network connection, where only wgpu can be checked.
#
# Environment: GPU_CHECK_BACKENDS (default "wgpu"), GPU_CHECK_AGENTS (default
# 10,50,100,200), GPU_CHECK_OUT (where the logs and the table go; default bench/gpu_check).
set -euo pipefail
cd "$(dirname "$0")/.."

backends=(${GPU_CHECK_BACKENDS:-wgpu})
agents="${GPU_CHECK_AGENTS:-10,50,100,200}"
out="${GPU_CHECK_OUT:-bench/gpu_check}"
mode=build
dir=""
case "${1:-}" in
    --pack) mode=pack; dir="${2:?--pack DIR}" ;;
    --prebuilt) mode=prebuilt; dir="${2:?--prebuilt DIR}" ;;
    "") ;;
    *) echo "usage: $0 [--pack DIR | --prebuilt DIR]" >&2; exit 2 ;;
esac

# The executables the check runs, by name: the two test binaries, the bench and the trainer.
names=(sgm_model_lib backend_parity latency sgm-train)

build() {
    local features=()
    for b in "${backends[@]}"; do features+=("sgm-train/$b" "sgm-model/$b"); done
    local list
    list="$(IFS=,; echo "${features[*]}")"
    mkdir -p "$1"
    # Cargo prints each artifact as JSON; keep the executables' paths.
    {
        cargo test --release --locked --no-run --message-format=json -p sgm-model -p sgm-train \
            --features "$list" --lib --test backend_parity
        cargo bench --locked --no-run --message-format=json -p sgm-train --features "$list" --bench latency
        cargo build --release --locked --message-format=json -p sgm-train --features "$list" --bin sgm-train
    } | grep -o '"executable":"[^"]*"' | cut -d'"' -f4 | sort -u >"$1/executables.txt"
    local exe
    while read -r exe; do
        case "$(basename "$exe")" in
            sgm_model-*) cp "$exe" "$1/sgm_model_lib" ;;
            backend_parity-*) cp "$exe" "$1/backend_parity" ;;
            latency-*) cp "$exe" "$1/latency" ;;
            sgm-train) cp "$exe" "$1/" ;;
        esac
    done <"$1/executables.txt"
    for n in "${names[@]}"; do
        [[ -x "$1/$n" ]] || { echo "gpu_check: the build made no $n" >&2; exit 1; }
        strip "$1/$n" 2>/dev/null || true
    done
    echo "$list" >"$1/features.txt"
}

case "$mode" in
    pack) build "$dir"; du -sh "$dir"; exit 0 ;;
    build) dir="$(mktemp -d)"; build "$dir" ;;
    prebuilt) for n in "${names[@]}"; do [[ -x "$dir/$n" ]] || { echo "gpu_check: no $dir/$n" >&2; exit 1; }; done ;;
esac

mkdir -p "$out"
rows=()
row() { rows+=("| $1 | $2 | $3 |"); echo "== $1: $2 ($3)"; }
timed() { # name, log, command...: runs it, records pass/FAIL and its wall seconds
    local name="$1" log="$2"; shift 2
    local t0 status
    t0=$(date +%s.%N)
    if "$@" >"$log" 2>&1; then status=pass; else status="FAIL (see $log)"; fi
    row "$name" "$status" "$(awk -v a="$t0" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f s", b - a }')"
}

echo "cpu: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | xargs), $(nproc) threads" | tee "$out/machine.txt"
if command -v nvidia-smi >/dev/null; then
    echo "gpu: $(nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader)" | tee -a "$out/machine.txt"
fi

for b in "${backends[@]}"; do
    export SGM_TEST_GPU="$b"
    # wgpu must find an adapter (a skip would pass silently).
    [[ "$b" == wgpu ]] && export SGM_REQUIRE_WGPU=1
    timed "tests, $b: fused scan, conv, block (sgm-model)" "$out/test_model_$b.log" \
        "$dir/sgm_model_lib" --test-threads 4 mamba::
    timed "tests, $b: the whole model against ndarray (sgm-train)" "$out/test_parity_$b.log" \
        "$dir/backend_parity" --test-threads 1
    timed "latency, $b (paper, sgm; N = $agents)" "$out/latency_$b.md" \
        "$dir/latency" --device "$b" --agents "$agents" --repeats 5 --presets paper,sgm --train-steps 3
done
timed "latency, cpu (paper, sgm; N = $agents)" "$out/latency_cpu.md" \
    "$dir/latency" --device cpu --agents "$agents" --repeats 5 --presets paper,sgm --train-steps 3

# One short training run on the first backend: 2 epochs of the cpu preset on 40 simulated
# scenarios that the trainer generates on first use.
sim="$(mktemp -d)"
cat >"$sim/train.toml" <<EOF
[data]
dataset = "sim"
generate = { scenarios = 40, seed = 0 }
[model]
preset = "cpu"
[train]
epochs = 2
batch_size = 16
epoch_windows = 320
max_val_windows = 64
seed = 42
EOF
timed "training, ${backends[0]} (cpu preset, 2 epochs of 320 windows)" "$out/train_${backends[0]}.log" \
    "$dir/sgm-train" --config "$sim/train.toml" --data-dir "$sim/data" --device "${backends[0]}" --out "$sim/run" --quiet

{
    cat "$out/machine.txt"
    echo
    echo "| check | result | wall |"
    echo "|---|---|---|"
    printf '%s\n' "${rows[@]}"
    for f in "$out"/latency_*.md; do
        echo
        echo "### $(basename "$f" .md)"
        grep -E '^\||^device|^training|slope' "$f" || true
    done
} | tee "$out/summary.md"
! grep -q FAIL "$out/summary.md"
