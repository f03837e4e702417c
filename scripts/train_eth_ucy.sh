#!/usr/bin/env bash
# Train the five ETH/UCY leave-one-out scenes, then print the benchmark table.
#
#   scripts/train_eth_ucy.sh                 # paper configs (configs/<scene>.toml)
#   scripts/train_eth_ucy.sh quick           # CPU-sized configs (configs/quick/<scene>.toml)
#   scripts/train_eth_ucy.sh cpu             # the CPU recipe behind models/ (configs/cpu/<scene>.toml)
#   DEVICE=wgpu scripts/train_eth_ucy.sh     # on a GPU (builds with --features wgpu)
#
# Runs go to runs/<scene>; an interrupted scene resumes from its last checkpoint when the
# script is run again (sgm-train --resume starts a scene that has no checkpoint yet from the
# beginning, so every scene is run with it). Data: $SGM_DATA_DIR or datasets/ (see
# datasets/README.md).
set -euo pipefail
cd "$(dirname "$0")/.."

set_dir="configs"
case "${1:-}" in
    quick) set_dir="configs/quick" ;;
    cpu) set_dir="configs/cpu" ;;
    "") ;;
    *) echo "usage: $0 [quick|cpu]" >&2; exit 2 ;;
esac
device="${DEVICE:-ndarray}"
features=()
if [[ "$device" != "ndarray" ]]; then features=(--features "sgm-train/$device,sgm-eval/$device"); fi

cargo build --release --locked -p sgm-train -p sgm-eval "${features[@]}"
for scene in eth hotel univ zara1 zara2; do
    echo "== $scene ($set_dir/$scene.toml, $device)"
    start=$(date +%s)
    ./target/release/sgm-train --config "$set_dir/$scene.toml" --device "$device" --resume
    echo "== $scene took $(( $(date +%s) - start )) s"
done
./target/release/sgm-eval --scene all --device "$device" --markdown
