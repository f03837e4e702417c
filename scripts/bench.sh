#!/usr/bin/env bash
# Issue 6's performance table: forward latency against the number of agents (paper preset, cpu
# preset, paper preset with attention over the agents), analytic mixer FLOPs and the rate they
# imply, a matmul rate measured in the same run, and training throughput of configs/quick/eth.toml.
#
#   scripts/bench.sh                       # ndarray (the CPU default)
#   DEVICES="ndarray flex" scripts/bench.sh  # one table per backend, in one go
#   DEVICES=wgpu scripts/bench.sh          # on a GPU
#   BENCH_ARGS="--agents 1,10,50 --repeats 9" scripts/bench.sh
#
# Each table is printed and saved to bench/latency_<device>.md with the machine it ran on.
set -euo pipefail
cd "$(dirname "$0")/.."

mkdir -p bench
for device in ${DEVICES:-ndarray}; do
    features=()
    if [[ "$device" != "ndarray" ]]; then features=(--features "sgm-train/$device"); fi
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
    } 2>&1 | grep -v '^\s*\(Compiling\|Finished\|Running\|Downloaded\|Downloading\)' | tee "$out"
done
