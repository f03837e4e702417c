#!/usr/bin/env bash
# Fetch ETH/UCY and the SDD TrajNet split from their public sources into DEST (default: datasets/),
# in the layout sgm expects, and verify every file against scripts/datasets.sha256.
#
#   scripts/get_datasets.sh [DEST]
#
# Needs git, python3 (standard library only), sha256sum and access to github.com.
# Sources (pinned commits; see datasets/README.md):
#   ETH/UCY  abduallahmohamed/Social-STGCNN@333d3a57  datasets/ (the Social-GAN release)
#   SDD      PhyllisH/NMMP@b0c51c8d                   datasets/stanford/{train,test}/*.txt
#   scales   xupei0610/SocialVAE@eb23cbae             data/sdd/H_SDD.txt
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
dest="${1:-$root/datasets}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

fetch() { # repo commit dir
  git init -q "$3"
  git -C "$3" remote add origin "https://github.com/$1"
  git -C "$3" fetch -q --depth 1 origin "$2"
  git -C "$3" checkout -q FETCH_HEAD
}

echo "fetching sources into $work"
fetch abduallahmohamed/Social-STGCNN 333d3a57b4d2705e129b21aefefa09c79b2b9ae1 "$work/stgcnn"
fetch PhyllisH/NMMP b0c51c8d8c97ac2ea5ae30391c8ac5411ec8f3d1 "$work/nmmp"
fetch xupei0610/SocialVAE eb23cbae562bac2c2dcf0d81529e6ab2ac280962 "$work/socialvae"

mkdir -p "$dest/eth_ucy" "$dest/sdd"
for d in eth hotel univ zara1 zara2 raw; do
  rm -rf "${dest:?}/eth_ucy/$d"
  cp -r "$work/stgcnn/datasets/$d" "$dest/eth_ucy/$d"
done
python3 "$root/scripts/sdd_from_nmmp.py" "$work/nmmp/datasets/stanford" \
  "$work/socialvae/data/sdd/H_SDD.txt" "$dest/sdd"
cp "$work/socialvae/data/sdd/H_SDD.txt" "$dest/sdd/H_SDD.txt"

echo "verifying checksums"
(cd "$dest" && sha256sum --quiet -c "$root/scripts/datasets.sha256")
echo "done: $dest (run: cargo run --release -p sgm-data -- stats --data-dir $dest --scene all)"
