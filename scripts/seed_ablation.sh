#!/usr/bin/env bash
# An ablation over seeds: every configs/<set>/*.toml trained once per seed, each run's best/
# (picked on val) scored on its test split, and one markdown row per config with the mean ±
# sample std over the seeds of minADE / minFDE, the most probable mode's ADE, Col-I and Col-II,
# and the training seconds; then the baselines scored on the same windows (CVM, CVM-S), and each
# config's gap to the reference config (BASE; default full or off) in units of the larger of
# the two spreads.
#
#   scripts/seed_ablation.sh configs/collision        # runs/collision/<config>_seed<N>
#   scripts/seed_ablation.sh configs/triplet_hotel    # full against no_triplet on hotel
#   SEEDS="42 43" scripts/seed_ablation.sh configs/collision
#   RUNS=elsewhere scripts/seed_ablation.sh configs/collision
#   NO_BUILD=1 CARGO_TARGET_DIR=... scripts/seed_ablation.sh ...  # binaries built elsewhere
#   TRAIN_THREADS=1 ...                                 # threads per run (default: all cores)
#   ONLY="off" scripts/seed_ablation.sh configs/collision  # only these configs of the set
#   EVAL_ARGS="--scene-modes" EVAL_JSON=test_scene_modes.json scripts/seed_ablation.sh ...
#                                   # score the same runs another way (finished runs are kept)
#
# The seeds are the outer loop, so an ablation cut short has every config at its first seeds.
# An interrupted run resumes from its last checkpoint when the script is run again, and a
# finished one is not retrained. The configs of one set must share their data (the baseline rows
# are scored once, on the first config's windows). Simulated data is generated into
# $SGM_DATA_DIR/sim (default datasets/sim) on first use; real data is read from $SGM_DATA_DIR.
set -euo pipefail
cd "$(dirname "$0")/.."

dir="${1:?usage: $0 configs/<set> (a directory of configs)}"
dir="${dir%/}"
[[ -d "$dir" ]] || { echo "$0: $dir is not a directory of configs" >&2; exit 2; }
configs=("$dir"/*.toml)
[[ -e "${configs[0]}" ]] || { echo "$0: $dir holds no *.toml" >&2; exit 2; }
seeds="${SEEDS:-42 43 44}"
# Extra sgm-eval arguments, and the file each run's scores go to (test.json by default).
read -r -a eval_args <<< "${EVAL_ARGS:-}"
eval_json="${EVAL_JSON:-test.json}"
runs="${RUNS:-runs/$(basename "$dir")}"
bin="${CARGO_TARGET_DIR:-target}/release"
threads=()
if [[ -n "${TRAIN_THREADS:-}" ]]; then
    threads=(env "RAYON_NUM_THREADS=$TRAIN_THREADS" "MATMUL_NUM_THREADS=$TRAIN_THREADS")
fi
# NO_BUILD=1: use the binaries already in $bin. --workspace resolves Burn's features as every
# other README command does, so this build reuses theirs.
if [[ -z "${NO_BUILD:-}" ]]; then cargo build --release --locked --workspace; fi
mkdir -p "$runs"
names=()
for config in "${configs[@]}"; do
    name="$(basename "$config" .toml)"
    if [[ -z "${ONLY:-}" || " $ONLY " == *" $name "* ]]; then names+=("$name"); fi
done
[[ ${#names[@]} -gt 0 ]] || { echo "$0: ONLY=$ONLY names no config of $dir" >&2; exit 2; }

for seed in $seeds; do
    for name in "${names[@]}"; do
        out="$runs/${name}_seed$seed"
        echo "== $(basename "$out") ($dir/$name.toml)"
        start=$(date +%s)
        "${threads[@]}" "$bin/sgm-train" --config "$dir/$name.toml" --out "$out" --seed "$seed" \
            --resume --quiet
        echo "== $(basename "$out") took $(( $(date +%s) - start )) s"
        "${threads[@]}" "$bin/sgm-eval" --checkpoint "$out" "${eval_args[@]}" \
            --json "$out/$eval_json" > /dev/null
    done
done

python3 - "$runs" "$eval_json" "${names[*]}" $seeds <<'EOF'
import csv, json, os, statistics, sys
runs, eval_json, names, seeds = sys.argv[1], sys.argv[2], sys.argv[3].split(), sys.argv[4:]

def stat(values, scale=1.0, digits=3):
    v = [x * scale for x in values]
    if len(v) == 1:
        return f"{v[0]:.{digits}f}"
    return f"{statistics.mean(v):.{digits}f} ± {statistics.stdev(v):.{digits}f}"

def cells(m, n):
    col = lambda key: [r["collisions"][key] for r in m]
    return (f"{stat([r['min_ade'] for r in m])} | {stat([r['min_fde'] for r in m])} | "
            f"{stat([r['ade'] for r in m])} | {stat(col('col_i'), 100, 1)} | "
            f"{stat(col('col_ii'), 100, 1)} | {stat(col('truth'), 100, 1)}")

print("| config | seeds | minADE_20 (m) | minFDE_20 (m) | ADE (m) | Col-I % | Col-II % | truth % | train s |")
print("|---|---|---|---|---|---|---|---|---|")
reports, per_config = None, {}
for name in names:
    rows, seconds = [], []
    for seed in seeds:
        d = json.load(open(f"{runs}/{name}_seed{seed}/{eval_json}"))
        reports = reports or d
        rows.append(d["average"])
        with open(f"{runs}/{name}_seed{seed}/metrics.csv") as f:
            seconds.append(sum(float(r["seconds"]) for r in csv.DictReader(f)))
    per_config[name] = rows
    print(f"| {name} | {len(seeds)} | {cells(rows, len(seeds))} | {statistics.mean(seconds):.0f} |")
for b in reports["baselines"]:
    print(f"| {b['method']} (same windows) | | {cells([b['average']], 1)} | |")

# Each config against the reference (BASE, else full or off where the set has one, else the
# first): the gap in means over the larger sample std.
if len(seeds) > 1:
    first = os.environ.get("BASE") or next((n for n in ("full", "off") if n in names), names[0])
    print()
    for name in (n for n in names if n != first):
        for key in ("min_ade", "ade"):
            a = [r[key] for r in per_config[first]]
            b = [r[key] for r in per_config[name]]
            gap = statistics.mean(b) - statistics.mean(a)
            spread = max(statistics.stdev(a), statistics.stdev(b))
            sigmas = gap / spread if spread > 0 else float("inf")
            print(f"{name} − {first}, {key}: {gap:+.4f} m = {sigmas:+.1f} σ (σ = {spread:.4f})")
EOF
