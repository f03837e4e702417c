#!/usr/bin/env bash
# The performance table: forward latency against the number of agents (the paper, sgm and cpu
# presets, sgm with attention over the agents), analytic mixer FLOPs and the rate they
# imply, a matmul rate measured in the same run, and training throughput of configs/quick/eth.toml;
# then, where the ETH/UCY data is found (SGM_DATA_DIR, else datasets/), one real training epoch of
# configs/quick/eth.toml timed with /usr/bin/time: wall seconds, CPU seconds, the cores it kept
# busy ((user + sys) / wall) and its peak memory.
#
#   scripts/bench.sh                       # cpu: the binaries' default (ndarray)
#   DEVICES="ndarray flex" scripts/bench.sh  # one table per backend, in one go
#   DEVICES=wgpu scripts/bench.sh          # on a GPU (DEVICES=cuda on NVIDIA)
#   BENCH_ARGS="--agents 1,10,50 --repeats 9" scripts/bench.sh
#
# Each table is printed and saved to bench/latency_<device>.md with the machine it ran on.
set -euo pipefail
cd "$(dirname "$0")/.."

# One epoch of configs/quick/eth.toml on device $1 (cargo features after it), as a table row.
epoch_row() {
    local device="$1"; shift
    local data="${SGM_DATA_DIR:-datasets}"
    echo
    if [[ ! -d "$data/eth_ucy/eth" ]]; then
        echo "epoch of configs/quick/eth.toml: SKIPPED (no ETH/UCY data under $data; see datasets/README.md)"
        return
    fi
    cargo build --locked --release -p sgm-train "$@" --bin sgm-train
    local run times
    run="$(mktemp -d)"
    times="$run/time.txt"
    /usr/bin/time -f '%e %U %S %M' -o "$times" target/release/sgm-train --config configs/quick/eth.toml \
        --data-dir "$data" --device "$device" --epochs 1 --quiet --out "$run/out" >/dev/null
    read -r wall user sys rss <"$times"
    echo "| one epoch of configs/quick/eth.toml | wall s | CPU s (user + sys) | cores busy | peak memory |"
    echo "|---|---|---|---|---|"
    awk -v w="$wall" -v u="$user" -v s="$sys" -v m="$rss" -v d="$device" 'BEGIN {
        printf "| %s | %.1f | %.1f | %.2f | %.2f GB |\n", d, w, u + s, (u + s) / w, m / 1048576 }'
    rm -rf "$run"
}

mkdir -p bench
for device in ${DEVICES:-cpu}; do
    features=()
    # ndarray and flex are in the default build; the GPU backends are features.
    case "$device" in wgpu | cuda) features=(--features "sgm-train/$device") ;; esac
    out="bench/latency_${device}.md"
    {
        echo "# latency, $device, $(date -u +%Y-%m-%dT%H:%MZ)"
        echo "cpu: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | xargs), $(nproc) threads"
        if [[ "$device" == "wgpu" ]] && command -v nvidia-smi >/dev/null; then
            echo "gpu: $(nvidia-smi --query-gpu=name,driver_version --format=csv,noheader)"
        fi
        echo
        # shellcheck disable=SC2086
        cargo bench --locked -p sgm-train "${features[@]}" --bench latency -- --device "$device" ${BENCH_ARGS:-}
        epoch_row "$device" "${features[@]}"
    } 2>&1 | grep -v '^\s*\(Compiling\|Finished\|Running\|Downloaded\|Downloading\)' | tee "$out"
done
