#!/usr/bin/env python3
"""Build sgm's SDD TrajNet files from their public sources.

    python3 scripts/sdd_from_nmmp.py NMMP/datasets/stanford SocialVAE/data/sdd/H_SDD.txt datasets/sdd

Reads NMMP's `stanford/{train,test}/<scene>.txt` (space separated `frame track x y`, one
20-row block per track) and writes `train.csv` and `test.csv` with the header
`frame,track_id,x,y,scene`: scenes in name order, rows in file order, x and y exactly as written.
Reads SocialVAE's `H_SDD.txt` (tab separated, a `Ratio` column of meters per pixel for
measurements A and B of each scene image) and writes `meters_per_pixel.csv`.
Standard library only. See datasets/README.md.
"""

import csv
import os
import sys


def convert_split(src_dir, out_path):
    scenes = sorted(f[:-4] for f in os.listdir(src_dir) if f.endswith(".txt"))
    rows = 0
    with open(out_path, "w", newline="") as out:
        out.write("frame,track_id,x,y,scene\n")
        for scene in scenes:
            path = os.path.join(src_dir, scene + ".txt")
            with open(path) as f:
                for n, line in enumerate(f, 1):
                    fields = line.split()
                    if not fields:
                        continue
                    if len(fields) != 4:
                        raise SystemExit(f"{path}:{n}: expected 4 fields, found {len(fields)}")
                    frame, track = float(fields[0]), float(fields[1])
                    if frame != int(frame) or track != int(track):
                        raise SystemExit(f"{path}:{n}: non-integer frame or track id")
                    out.write(f"{int(frame)},{int(track)},{fields[2]},{fields[3]},{scene}\n")
                    rows += 1
    return len(scenes), rows


def convert_scales(h_path, out_path):
    ratios = {}
    with open(h_path, newline="") as f:
        for rec in csv.DictReader(f, delimiter="\t"):
            scene = rec["File"].strip().rsplit(".", 1)[0]
            ratios.setdefault(scene, {})[rec["Version"].strip()] = rec["Ratio"].strip()
    with open(out_path, "w", newline="") as out:
        out.write("scene,meters_per_pixel_A,meters_per_pixel_B\n")
        for scene, r in ratios.items():
            out.write(f"{scene},{r.get('A', '')},{r.get('B', '')}\n")
    return len(ratios)


def main():
    if len(sys.argv) != 4:
        raise SystemExit(__doc__)
    stanford, h_sdd, out_dir = sys.argv[1:]
    os.makedirs(out_dir, exist_ok=True)
    for split in ("train", "test"):
        scenes, rows = convert_split(os.path.join(stanford, split), os.path.join(out_dir, split + ".csv"))
        print(f"{split}.csv: {scenes} scenes, {rows} rows")
    print(f"meters_per_pixel.csv: {convert_scales(h_sdd, os.path.join(out_dir, 'meters_per_pixel.csv'))} scenes")


if __name__ == "__main__":
    main()
