#!/usr/bin/env python3
"""Window and agent counts of the Social-GAN ETH/UCY loader, as an independent reference.

A plain-Python transcription of the windowing loop of `TrajectoryDataset.__init__` in
agrimgupta92/sgan (`sgan/data/trajectories.py`): unique frames per file, a window of seq_len
frames at every `skip`-th index, an agent kept when its first and last row in the window are
`seq_len` frames apart, a window kept when `num_peds_considered > min_ped`. Where Social-GAN
would crash (an agent that passes that check but misses a middle frame, so its array does not
fit), this script stops with an error too.

It shares no code with the Rust loader; `crates/sgm-data/tests/shared_data.rs` compares the two.

    python3 scripts/sgan_window_counts.py datasets > counts.json
"""

import json
import math
import os
import sys

SCENES = ["eth", "hotel", "univ", "zara1", "zara2"]
SPLITS = ["train", "val", "test"]


def read_file(path):
    data = []
    with open(path) as f:
        for line in f:
            line = line.strip().split("\t")
            data.append([float(i) for i in line])
    return data


def count_file(path, obs_len=8, pred_len=12, skip=1, min_ped=1):
    seq_len = obs_len + pred_len
    data = read_file(path)
    frames = sorted(set(row[0] for row in data))
    frame_data = [[row for row in data if row[0] == frame] for frame in frames]
    num_sequences = int(math.ceil((len(frames) - seq_len + 1) / skip))
    windows = agents = 0
    for idx in range(0, num_sequences * skip + 1, skip):
        curr_seq_data = [row for fd in frame_data[idx : idx + seq_len] for row in fd]
        peds_in_curr_seq = sorted(set(row[1] for row in curr_seq_data))
        num_peds_considered = 0
        for ped_id in peds_in_curr_seq:
            curr_ped_seq = [row for row in curr_seq_data if row[1] == ped_id]
            pad_front = frames.index(curr_ped_seq[0][0]) - idx
            pad_end = frames.index(curr_ped_seq[-1][0]) - idx + 1
            if pad_end - pad_front != seq_len:
                continue
            if len(curr_ped_seq) != seq_len:
                raise SystemExit(f"{path}: ped {ped_id} at window {idx}: Social-GAN would crash")
            num_peds_considered += 1
        if num_peds_considered > min_ped:
            windows += 1
            agents += num_peds_considered
    return windows, agents, len(frames)


def main():
    root = sys.argv[1] if len(sys.argv) > 1 else "datasets"
    out = {}
    for scene in SCENES:
        out[scene] = {}
        for split in SPLITS:
            d = os.path.join(root, "eth_ucy", scene, split)
            files = sorted(f for f in os.listdir(d) if f.endswith(".txt"))
            w = a = fr = 0
            for name in files:
                cw, ca, cf = count_file(os.path.join(d, name))
                w, a, fr = w + cw, a + ca, fr + cf
            out[scene][split] = {"files": len(files), "windows": w, "agents": a, "frames": fr}
    json.dump(out, sys.stdout, indent=1, sort_keys=True)
    print()


if __name__ == "__main__":
    main()
