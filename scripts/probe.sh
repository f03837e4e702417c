#!/usr/bin/env bash
# The interaction probe: trains `full` and `minimal` (configs/probe/) on the follow probe
# (`sgm-sim generate --layout follow`: chains of walkers, each repeating its predecessor's path
# one second later) through `scripts/ablation.sh probe`, which prints their ablation table;
# then each run's test rows beside constant velocity's, and the flow table (how far a
# neighbour's track moves each forecast).
#
#   scripts/probe.sh                     # train (or resume) both, then print
#   SEEDS="42 43 44" scripts/probe.sh    # each once per seed: runs/probe/<name>_seed<N>
#
# A model that cannot see its neighbours cannot predict a follower's turn; the probe tests the
# social path and is reported beside the paper's benchmark, never in place of it. The probe's
# data is generated into $SGM_DATA_DIR/sim_follow (default datasets/sim_follow) on first use.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/ablation.sh probe
dirs=()
for dir in runs/probe/*/; do
    dir="${dir%/}"
    dirs+=("$dir")
    echo "== $dir (test split, CVM and CVM-S beside)"
    ./target/release/sgm-eval --checkpoint "$dir" --markdown
done
./target/release/sgm-eval --flow "$(IFS=,; echo "${dirs[*]}")" --markdown
