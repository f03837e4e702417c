#!/usr/bin/env bash
# The collision term's ablation on the simulated crowd: configs/collision/off.toml (the offline
# default, configs/sim.toml key for key) against configs/collision/lambda_*.toml (the same with
# lambda_col = 0.1 and 1), once per seed, each run's best checkpoint scored on the test split.
# Prints one markdown row per config: the mean ± sample std over the seeds of minADE / minFDE, the most
# probable mode's ADE, Col-I and Col-II, and the training seconds.
#
#   scripts/collision_ablation.sh              # seeds 42 43 44, runs/collision/<config>_seed<N>
#   SEEDS="42 43" scripts/collision_ablation.sh
#   NO_BUILD=1 CARGO_TARGET_DIR=... scripts/collision_ablation.sh   # binaries built elsewhere
#
# An interrupted run resumes from its last checkpoint when the script is run again, and a finished
# one is not retrained. The simulated data is generated into $SGM_DATA_DIR/sim (default
# datasets/sim) on first use.
set -euo pipefail
cd "$(dirname "$0")/.."

seeds="${SEEDS:-42 43 44}"
runs="${RUNS:-runs/collision}"
bin="${CARGO_TARGET_DIR:-target}/release"
# NO_BUILD=1: use the binaries already in $bin.
if [[ -z "${NO_BUILD:-}" ]]; then cargo build --release --locked -p sgm-train -p sgm-eval; fi
mkdir -p "$runs"
names="off lambda_0.1 lambda_1"
for name in $names; do
    config="configs/collision/$name.toml"
    for seed in $seeds; do
        out="$runs/${name}_seed$seed"
        echo "== $(basename "$out")"
        start=$(date +%s)
        "$bin/sgm-train" --config "$config" --out "$out" --seed "$seed" --resume --quiet
        echo "== $(basename "$out") took $(( $(date +%s) - start )) s"
        "$bin/sgm-eval" --checkpoint "$out" --json "$out/test.json" > /dev/null
    done
done

python3 - "$runs" "$names" $seeds <<'EOF'
import csv, json, statistics, sys
runs, names, seeds = sys.argv[1], sys.argv[2].split(), sys.argv[3:]

def stat(values, scale=1.0, digits=3):
    v = [x * scale for x in values]
    if len(v) == 1:
        return f"{v[0]:.{digits}f}"
    return f"{statistics.mean(v):.{digits}f} ± {statistics.stdev(v):.{digits}f}"

print("| config | seeds | minADE_20 (m) | minFDE_20 (m) | ADE (m) | Col-I % | Col-II % | truth % | train s |")
print("|---|---|---|---|---|---|---|---|---|")
for name in names:
    rows, seconds = [], []
    for seed in seeds:
        d = json.load(open(f"{runs}/{name}_seed{seed}/test.json"))
        rows.append(d["average"])
        with open(f"{runs}/{name}_seed{seed}/metrics.csv") as f:
            seconds.append(sum(float(r["seconds"]) for r in csv.DictReader(f)))
    col = lambda key: [r["collisions"][key] for r in rows]
    print(f"| {name} | {len(seeds)} | {stat([r['min_ade'] for r in rows])} | "
          f"{stat([r['min_fde'] for r in rows])} | {stat([r['ade'] for r in rows])} | "
          f"{stat(col('col_i'), 100, 1)} | {stat(col('col_ii'), 100, 1)} | "
          f"{stat(col('truth'), 100, 1)} | {statistics.mean(seconds):.0f} |")
EOF
