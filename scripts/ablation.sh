#!/usr/bin/env bash
# The ablation tables on the simulated crowd: the paper's module ablation (full, w/o global
# scan, w/o community, w/o triplet, minimal) and number of modes (K = 1, 5, 20) (Sec. IV-A);
# and the accuracy ablation of design §13 (each default switched off alone, and the paper's
# literal reading), on the simulated crowd and on the held-out ETH/UCY scene hotel.
#
#   scripts/ablation.sh                  # train the seven configs/ablation/*.toml, then print
#   scripts/ablation.sh accuracy         # the ten configs/ablation_accuracy/*.toml
#   scripts/ablation.sh accuracy_hotel   # the same ten on hotel (configs/ablation_accuracy_hotel,
#                                        # configs/quick/hotel.toml's job; needs $SGM_DATA_DIR)
#   scripts/ablation.sh long             # full and no_community at 24 epochs (configs/ablation_long)
#   scripts/ablation.sh neighbourhood    # the CPU recipe with the neighbourhood scan, pooling,
#                                        # off, and minimal (configs/ablation_neighbourhood)
#   scripts/ablation.sh curves           # the CPU recipe (configs/cpu/sim.toml) as full, minimal
#                                        # and no_triplet (configs/curves): its module ablation
#   scripts/ablation.sh probe            # full and minimal on the follow probe (configs/probe;
#                                        # scripts/probe.sh adds the CVM rows and the flow table)
#   DEVICE=wgpu scripts/ablation.sh      # on a GPU (builds with --features wgpu)
#   SEEDS="42 43 44" scripts/ablation.sh # every config once per seed (train.seed overridden):
#                                        # runs/ablation/<name>_seed<N>, one row per config
#                                        # with mean ± std over its seeds
#
# Runs go to runs/ablation/<name> (runs/ablation_accuracy/<name>); an interrupted run resumes from its last checkpoint when the
# script is run again, and a finished one is not retrained. The simulated data is generated into
# $SGM_DATA_DIR/sim (default datasets/sim) on first use. The tables score each run's best
# checkpoint on its own test split (simulated or hotel) with all of its modes (sgm-eval --ablation).
set -euo pipefail
cd "$(dirname "$0")/.."

set_name="${1:-modules}"
case "$set_name" in
    modules) configs=configs/ablation; runs=runs/ablation ;;
    accuracy) configs=configs/ablation_accuracy; runs=runs/ablation_accuracy ;;
    accuracy_hotel) configs=configs/ablation_accuracy_hotel; runs=runs/ablation_accuracy_hotel ;;
    long) configs=configs/ablation_long; runs=runs/ablation_long ;;
    neighbourhood) configs=configs/ablation_neighbourhood; runs=runs/ablation_neighbourhood ;;
    curves) configs=configs/curves; runs=runs/curves ;;
    probe) configs=configs/probe; runs=runs/probe ;;
    *) echo "usage: $0 [modules|accuracy|accuracy_hotel|long|neighbourhood|curves|probe]" >&2; exit 2 ;;
esac
device="${DEVICE:-ndarray}"
features=()
if [[ "$device" != "ndarray" ]]; then features=(--features "sgm-train/$device,sgm-eval/$device"); fi

cargo build --release --locked -p sgm-train -p sgm-eval "${features[@]}"
total=$(date +%s)
for config in "$configs"/*.toml; do
    name=$(basename "$config" .toml)
    # Without SEEDS, each config's own train.seed and runs/<set>/<name>, as before.
    for seed in ${SEEDS:-config}; do
        out="$runs/$name"
        seed_args=()
        if [[ "$seed" != config ]]; then
            out="$runs/${name}_seed$seed"
            seed_args=(--seed "$seed")
        fi
        echo "== $(basename "$out") ($config, $device)"
        start=$(date +%s)
        # --resume continues an interrupted run and starts one that has no checkpoint yet.
        ./target/release/sgm-train --config "$config" --device "$device" --out "$out" --quiet \
            --resume "${seed_args[@]}"
        echo "== $(basename "$out") took $(( $(date +%s) - start )) s"
    done
done
echo "== training took $(( $(date +%s) - total )) s"
./target/release/sgm-eval --ablation "$runs" --device "$device" --markdown
